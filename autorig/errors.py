"""Exceptions autorig raises on purpose, and the exit codes they map to.

The CLI turns any :class:`AutorigError` into one line on stderr and exit code 1, or the
error's own ``exit_code`` (the :class:`MeshInputError` kinds, :data:`EXIT_CODES`);
anything else escaping is a bug.
"""
from __future__ import annotations


class AutorigError(Exception):
    """Base class for errors autorig reports to the user rather than crashing on."""


class InputError(AutorigError):
    """The user's input (file, option, configuration) cannot be used as given."""


class UsageError(Exception):
    """Options that cannot be used together or out of range: the command prints
    ``autorig CMD: error: ...`` and exits 2, as argparse does for its own checks."""

    exit_code = 2


def one_line(e: BaseException) -> str:
    """The message of ``e`` on one line (its type name when empty), as the CLI, the batch summary and
    the demo print it: a message spanning lines would break stderr's one-line-per-error rule."""
    return " ".join((str(e).strip() or type(e).__name__).split())


def short_line(e: BaseException, n: int = 160) -> str:
    """:func:`one_line` cut to ``n`` characters (a reader's message can quote a whole file line)."""
    s = one_line(e)
    return s if len(s) <= n else s[: n - 3] + "..."


class MeshInputError(InputError):
    """An input that cannot be rigged; ``exit_code`` is what ``autorig rig`` returns."""

    exit_code = 1


class UnreadableInputError(MeshInputError):
    """The file is missing, unreadable, empty, truncated or of an unsupported format."""

    exit_code = 3


class NoMeshError(MeshInputError):
    """The file parses but holds no mesh geometry."""

    exit_code = 4


class DegenerateMeshError(MeshInputError):
    """The mesh is empty or degenerate (no area: all triangles collinear, or zero size)."""

    exit_code = 5


class NonFiniteError(MeshInputError):
    """Vertex coordinates are NaN or infinite."""

    exit_code = 6


class PointCloudError(MeshInputError):
    """Vertices but no faces."""

    exit_code = 7


class TooThinError(MeshInputError):
    """The mesh encloses no volume at the voxel grid's resolution (a plane, a sheet)."""

    exit_code = 8


#: Exit codes of ``autorig rig`` (and ``demo`` / ``animate``), documented in one place.
EXIT_CODES: dict[int, str] = {
    0: "success (warnings, if any, are printed and written to report.json)",
    1: "other input or configuration error (one line on stderr)",
    2: "usage error (bad options or arguments)",
    3: "unreadable file: missing, empty, truncated, corrupt or unsupported format",
    4: "no mesh in the file",
    5: "empty or degenerate mesh (no area)",
    6: "NaN or infinite vertex coordinates",
    7: "point cloud: vertices but no faces",
    8: "mesh too thin to voxelise (encloses no volume)",
    9: "bad --joints file: unknown name, NaN, a joint given twice, or far outside the mesh",
    10: "with --strict: the rig was written but its self-check verdict is failed",
}
