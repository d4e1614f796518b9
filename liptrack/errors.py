"""One family for the errors a user causes: a footage, option, file or rig that cannot be
used. Each names the file (or option) and the problem in one line; the command line prints
it and exits 1 (2 for a bad argument), the Blender extension reports it. Anything else that
escapes is a bug, and shows as one."""


class LiptrackError(Exception):
    """Base of every user-facing error (FootageError, OutputError, RigError, ...)."""


class AnalysisError(Exception):
    """The analysis of one frame failed (a snake diverged, hue features out of range): that
    frame is lost with this reason, the tracking goes on. Not a user's error."""
