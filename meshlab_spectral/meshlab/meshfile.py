"""What a mesh file declares, read with numpy before pymeshlab sees it.

pymeshlab's loaders trust their input: an OFF or PLY face that indexes a
missing vertex loads silently while the loader's normal update writes past
the vertex array (heap damage that crashes the process later, far from the
file: measured with valgrind), and vertices with NaN/inf coordinates are
dropped together with their faces, which renumbers the faces. So every file
is scanned first: :func:`scan_mesh_file` parses the vertex coordinates and
the polygon faces of OFF, PLY (ASCII and binary), OBJ and STL files and
reports the first problem; only a clean file is handed to pymeshlab, and
what pymeshlab then loaded is compared with what the file declares.

numpy only (no pymeshlab).
"""

from __future__ import annotations

import os
import struct


from .mesh_scan import MeshFileScan, _failed, _scan_obj, _scan_off, _scan_stl
from .ply_scan import _scan_ply

__all__ = ["MeshFileScan", "scan_mesh_file", "MESH_FORMATS", "up_axis_for", "UP_COMMENT"]


MESH_FORMATS = (".ply", ".off", ".obj", ".stl")


#: Formats whose convention is y up (OBJ, glTF, COLLADA, X3D/VRML); others
#: (PLY, OFF, STL, the Princeton benchmark's meshes) are z up unless they say otherwise.
Y_UP_FORMATS = (".obj", ".gltf", ".glb", ".dae", ".x3d", ".wrl", ".fbx")


#: The PLY header comment in which the package's outputs keep their input's up axis
#: (``comment up_axis y``): a y-up OBJ segmented into a PLY stays y up for the viewers.
UP_COMMENT = "up_axis"


def up_axis_for(path):
    """The up axis of a mesh file: ``"x"``, ``"y"`` or ``"z"``.

    A PLY's ``comment up_axis A`` line wins (the package writes one into its outputs);
    otherwise the format's convention (:data:`Y_UP_FORMATS` are y up, the rest z up).
    """
    ext = os.path.splitext(str(path))[1].lower()
    if ext == ".ply":
        try:
            with open(path, "rb") as fh:
                for _ in range(200):  # the header's first lines
                    parts = fh.readline().decode("ascii", "replace").split()
                    if parts[:1] == ["end_header"]:
                        break
                    if parts[:2] == ["comment", UP_COMMENT] and len(parts) > 2 \
                            and parts[2] in ("x", "y", "z"):
                        return parts[2]
        except OSError:
            pass
    return "y" if ext in Y_UP_FORMATS else "z"


def scan_mesh_file(path):
    """Parse a mesh file's vertices and faces; never raises on file content.

    Parameters
    ----------
    path : str

    Returns
    -------
    MeshFileScan, or None for a format this module does not read.
    """
    ext = os.path.splitext(path)[1].lower()
    readers = {".off": _scan_off, ".ply": _scan_ply, ".obj": _scan_obj, ".stl": _scan_stl}
    if ext not in readers:
        return None
    fmt = ext[1:]
    try:
        return readers[ext](path)
    except PermissionError as exc:
        return _failed(fmt, f"cannot read the file ({exc.strerror})")
    except OSError as exc:
        return _failed(fmt, f"cannot read the file ({exc.strerror or exc})")
    except (ValueError, IndexError, KeyError, struct.error, UnicodeDecodeError, OverflowError) \
            as exc:
        return _failed(fmt, f"malformed {fmt.upper()} data ({exc})")
