"""The exceptions autofdp raises for bad input; the CLI prints them as one line."""


class AutofdpError(Exception):
    """Base class: a problem with the user's input or environment, not a bug.

    The message must say what was wrong, where, and what to do about it.
    """


class MeshError(AutofdpError):
    """A mesh file that cannot be used (missing, corrupt, no faces, no face on it...)."""


class FapuError(AutofdpError):
    """Labelled points that cannot measure the face frame or the FAPU (missing, coincident, or
    a unit non-positive): the labelling is inconsistent, e.g. a mouth above the nose."""


class RigError(AutofdpError):
    """A rig file that is missing, malformed, or does not match its mesh."""


class FapFormatError(AutofdpError):
    """A malformed .fap file; the message carries ``file:line``."""


class OutputError(AutofdpError):
    """An output path that cannot be written."""


class AudioError(AutofdpError):
    """An audio file (``--wav``) that is missing, unreadable or not a WAV file."""


class VideoError(AutofdpError):
    """A video that cannot be read, or in which no usable face is found (``autofdp capture``)."""
