"""User-facing errors: one line saying which input is wrong and what to do.

The CLI prints ``cbm: <message>`` and exits with status 2 for any :class:`CbmError`; anything else
is a bug and keeps its traceback.
"""


class CbmError(Exception):
    """An error in the user's input, reported as one line without a traceback."""


class CaptureError(CbmError):
    """A capture (manifest, light file or image) cannot be used as given."""


class ModelFileError(CbmError):
    """A model file is missing, corrupt, foreign or of an unsupported version."""
