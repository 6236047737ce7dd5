"""User-facing errors: one line naming the problem and the fix; the CLI exits with status 2."""


class PixelpilotError(Exception):
    """An error caused by input the user can fix (config, data, paths). Printed as one line."""


class ConfigError(PixelpilotError):
    """A config file or override that does not validate."""
