"""Exceptions the CLI turns into one-line messages and exit status 2."""


class AdaptError(Exception):
    """A user-facing error: the message names the file, key or value at fault."""


class ConfigError(AdaptError):
    """Invalid configuration: unknown key, wrong type or an inconsistent setting."""


class DataError(AdaptError):
    """Invalid or missing data on disk."""


class BadImageError(DataError):
    """An image file that cannot be decoded."""

    def __init__(self, path, reason: str):
        self.path, self.reason = path, reason
        super().__init__(f"cannot read image {path}: {reason}")

    def __reduce__(self):
        # pickled out of a DataLoader worker: rebuilt from both arguments, not the message
        return type(self), (self.path, self.reason)
