"""Estimation: own-ship navigation now; contact tracking with the sonar issue."""
