"""Exceptions every backend raises, so callers handle one family whatever the transport."""


class ChipError(Exception):
    """Base class of every error this package raises about a chip or its configuration."""


class ConfigError(ChipError):
    """A board file, calibration file or URL is malformed; the message names the field."""


class BackendNotFoundError(ConfigError):
    """No backend is registered for the URL's scheme."""


class LimitError(ChipError, ValueError):
    """A request would drive the hardware outside the board limits; nothing was sent."""


class ChipClosedError(ChipError):
    """The chip was used after `close()`."""


class ChipConnectionError(ChipError):
    """The transport to the chip failed (unplugged board, timeout after retries, ...)."""
