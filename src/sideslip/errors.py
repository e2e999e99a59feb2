"""Domain exceptions.

Every error the package raises on purpose is a :class:`SideslipError`. Each concrete class also
subclasses the matching built-in (``ValueError``, ``KeyError``, ``OSError``) so that generic
handlers keep working. Messages name the channel, the time span and the offending values, and
say what to try (see ``STYLE.md``: "errors are for people").
"""

from __future__ import annotations


class SideslipError(Exception):
    """Base class of every error raised on purpose by :mod:`sideslip`."""


class ChannelMissingError(SideslipError, KeyError):
    """A channel an operation needs is not in the recording."""

    def __str__(self) -> str:  # KeyError would otherwise repr() the message
        return str(self.args[0]) if self.args else ""


class TimeBaseError(SideslipError, ValueError):
    """Timestamps are non-monotonic, duplicated, or have gaps that the caller did not accept."""


class NonFiniteError(SideslipError, ValueError):
    """A channel holds NaN or infinite values."""


class UnitError(SideslipError, ValueError):
    """A channel's values are implausible for its declared unit (e.g. degrees given as rad)."""


class SignalError(SideslipError, ValueError):
    """A channel is stuck, clipped, or otherwise unusable."""


class ReaderError(SideslipError, ValueError):
    """A file cannot be read as a log: unknown format, empty, truncated, bad mapping."""


class MappingError(ReaderError):
    """A user mapping file is malformed or refers to columns that are not in the log."""


class VehicleError(SideslipError, ValueError):
    """A vehicle parameter set is incomplete or physically implausible."""


class ArtifactError(SideslipError, ValueError):
    """A model artifact is corrupt, tampered with, or does not fit the data it is used on."""


class ConfigError(SideslipError, ValueError):
    """A configuration value is out of range or inconsistent."""


class NotFittedError(SideslipError, RuntimeError):
    """An observer that needs training was used before :meth:`fit`."""


class SimulationError(SideslipError, RuntimeError):
    """A simulated scenario diverged or produced non-finite states."""
