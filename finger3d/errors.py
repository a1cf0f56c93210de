"""The project's own error types. Every failure a user can cause raises one of these.

Each carries a one-line message that names the file (when there is one) and the problem, and an
``exit_code`` that the CLI returns (distinct per kind of problem).
"""
from __future__ import annotations


class Finger3DError(Exception):
    """Base class. ``str(err)`` is the one-line message shown to the user."""

    exit_code = 1

    def __init__(self, message: str, path: str | None = None):
        self.path = None if path is None else str(path)
        super().__init__(f"{self.path}: {message}" if self.path else message)


class InputNotFoundError(Finger3DError):
    """The input path does not exist or is a directory."""
    exit_code = 3


class ImageDecodeError(Finger3DError):
    """The file exists but is empty, truncated, corrupt or not an image."""
    exit_code = 4


class ImageSizeError(Finger3DError):
    """The image is too small to hold a fingerprint or larger than the configured limit."""
    exit_code = 5


class NoFingerError(Finger3DError):
    """The image holds no usable finger (blank, uniform, or no ridge pattern found)."""
    exit_code = 6


class OutputError(Finger3DError):
    """The output folder cannot be created or written."""
    exit_code = 7


class WeightsError(Finger3DError):
    """The network weights file is missing or corrupt."""
    exit_code = 8


class ConfigError(Finger3DError):
    """A configuration value is out of range."""
    exit_code = 2


class ProcessingError(Finger3DError):
    """A processing stage failed on this image for a reason not covered above (message names
    the stage and the underlying error); the image is skipped, the batch goes on."""
    exit_code = 9


#: every exit code the ``finger3d`` command can return for a project error, by error type
EXIT_CODES = {cls.__name__: cls.exit_code for cls in (
    Finger3DError, ConfigError, InputNotFoundError, ImageDecodeError, ImageSizeError,
    NoFingerError, OutputError, WeightsError, ProcessingError)}
