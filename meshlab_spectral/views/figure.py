"""What both picture backends share: the file formats, literal titles, the atomic write."""

from __future__ import annotations

import os

from ..errors import ParameterError
from ..meshlab import fileio

__all__ = ["picture_formats", "check_picture_path", "literal_text", "write_figure"]


def picture_formats():
    """Extensions matplotlib writes (``{"png": "Portable Network Graphics", ...}``)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return FigureCanvasBase.get_supported_filetypes()


def check_picture_path(path):
    """Refuse, before any work, a picture path whose extension matplotlib cannot write.

    Raises
    ------
    ParameterError naming the path and the formats (no extension at all included: the
    format is read from it).
    """
    ext = os.path.splitext(os.fspath(path))[1].lower().lstrip(".")
    try:
        formats = picture_formats()
    except ImportError:
        raise ParameterError("render needs matplotlib (pip install 'meshlab-spectral[render]')") \
            from None
    if ext not in formats:
        raise ParameterError(f"cannot draw {path}: " + (f"{ext!r} is not a picture format"
                                                         if ext else "no extension")
                             + f"; use one of .{', .'.join(sorted(formats))}")


def literal_text(text):
    """``text`` as matplotlib draws it literally: ``$`` does not start mathtext."""
    return text.replace("$", r"\$")


def write_figure(fig, path):
    """Save a matplotlib figure to ``path`` atomically (format from the extension)."""
    fmt = os.path.splitext(os.fspath(path))[1].lower().lstrip(".") or None

    def write(tmp):
        fig.savefig(tmp, dpi=100, format=fmt)

    fileio.atomic_write(path, write)
