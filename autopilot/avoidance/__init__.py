"""Collision avoidance: the seed paper's advanced-bearing method (geometry first; the manoeuvre logic
builds on it)."""
