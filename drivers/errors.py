"""The project's small error tree. Startup errors are raised; in the loop, devices report status."""


class UkwialError(Exception):
    """Base of every error this project raises on purpose."""


class ConfigError(UkwialError):
    """A configuration or scenario file that cannot be used as written."""


class DriverError(UkwialError):
    """A device or bus that cannot be opened or used."""
