"""Point cloud and pose files for the perception library: PCD, PLY, NPZ, rosbag2, 4x4 poses.

The core is numpy only (PLY, NPZ, PointCloud2 decoding, poses); PCD needs ``pypcd4`` and
rosbag2 needs ``rosbags``, both imported when such a file is read, with an install hint.

A cloud spec is a path: ``scan.pcd``, ``scan.ply``, ``scan.npz`` (arrays ``xyz`` (N,3) or
``x``, ``y``, ``z``, optional ``intensity``), or a rosbag2 topic ``BAG:/topic[:index]`` (BAG a
bag folder or its ``.mcap`` / ``.db3`` file; index the message number, default 0, negative
counts from the end) holding ``sensor_msgs/msg/PointCloud2``.
"""

from __future__ import annotations

import json
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lasersam.types import LaserSAMError, PointCloud, check_pose

DEFAULT_INTENSITY = 0.0  # used (with a warning) when a file has no intensity field
# sensor_msgs/msg/PointField datatypes -> numpy
POINTFIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}
_BAG_SPEC = re.compile(r"^(?P<bag>.+?):(?P<topic>/[^:]*)(?::(?P<index>-?\d+))?$")


class CloudFileError(LaserSAMError):
    """A cloud or pose file is missing, malformed, or lacks a required field."""


@dataclass
class LoadedCloud:
    """A cloud read from a file.

    Attributes:
        xyz: (N,3) float64 [m], the file's frame, finite rows only.
        intensity: (N,) float32 (``DEFAULT_INTENSITY`` where the file has none).
        fields: every field of the file as (N,) arrays, NaN rows dropped (``x``, ``y``, ...).
        source: the spec it was read from.
        notes: one line per repair made (missing intensity, dropped NaN rows).
    """

    xyz: NDArray[np.float64]
    intensity: NDArray[np.float32]
    fields: dict[str, NDArray] = field(default_factory=dict)
    source: str = ""
    notes: list[str] = field(default_factory=list)

    def to_point_cloud(self) -> PointCloud:
        """As the detector's :class:`~lasersam.types.PointCloud`."""
        return PointCloud(self.xyz, self.intensity)


def _need(module: str, package: str, what: str) -> Any:
    try:
        return __import__(module, fromlist=["_"])
    except ImportError:
        raise CloudFileError(f"reading {what} needs {package}: pip install {package}") from None


# --------------------------------------------------------------------------- PointCloud2
def pointcloud2_dtype(fields: list[tuple[str, int, int, int]], point_step: int,
                      big_endian: bool = False) -> np.dtype:
    """The numpy structured dtype of a PointCloud2 point.

    Args:
        fields: ``(name, offset, datatype, count)`` per ``sensor_msgs/msg/PointField``.
        point_step: bytes per point (padding included).
        big_endian: the message's ``is_bigendian``.
    """
    order = ">" if big_endian else "<"
    names, formats, offsets = [], [], []
    for name, offset, datatype, count in fields:
        if datatype not in POINTFIELD_DTYPES:
            raise CloudFileError(f"PointField {name!r}: unknown datatype {datatype}")
        names.append(name)
        base = order + POINTFIELD_DTYPES[datatype]
        formats.append(base if count == 1 else (base, (count,)))
        offsets.append(offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets,
                     "itemsize": point_step})


def decode_pointcloud2(msg: Any) -> dict[str, NDArray]:
    """Fields of a deserialised ``sensor_msgs/msg/PointCloud2`` as (N,) arrays (N = w * h).

    ``msg`` is the rosbags message class (generated at run time, so typed ``Any``).
    """
    fields = [(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    dt = pointcloud2_dtype(fields, msg.point_step, bool(msg.is_bigendian))
    n = int(msg.width) * int(msg.height)
    data = np.asarray(msg.data, np.uint8)
    if msg.height > 1 and msg.row_step != msg.width * msg.point_step:
        rows = data.reshape(msg.height, msg.row_step)[:, : msg.width * msg.point_step]
        data = np.ascontiguousarray(rows).reshape(-1)
    if data.size < n * msg.point_step:
        raise CloudFileError(f"PointCloud2 data holds {data.size} bytes, {n} points need "
                             f"{n * msg.point_step}")
    arr = np.frombuffer(data[: n * msg.point_step].tobytes(), dtype=dt, count=n)
    return {name: np.ascontiguousarray(arr[name]).astype(arr[name].dtype.newbyteorder("="))
            for name in dt.names}


def _bag_dir(path: Path) -> Path:
    if path.is_file() and (path.parent / "metadata.yaml").is_file():
        return path.parent
    return path


def read_rosbag2_messages(bag: str | Path, topic: str,
                          index: int | None = None) -> list[tuple[int, Any]]:
    """Messages of ``topic`` in a rosbag2: ``(log time [ns], deserialised message)``.

    All of them, or only message ``index`` (negative counts from the end; only that one is
    deserialised).
    """
    highlevel = _need("rosbags.highlevel", "rosbags", "rosbag2 files")
    path = _bag_dir(Path(bag))
    if not path.exists():
        raise CloudFileError(f"{bag}: no such bag")
    try:
        with highlevel.AnyReader([path]) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                known = sorted({c.topic for c in reader.connections})
                raise CloudFileError(f"{bag}: no topic {topic}; topics: {', '.join(known)}")
            total = sum(c.msgcount for c in conns)
            if index is not None and not -total <= index < total:
                raise CloudFileError(f"{bag}:{topic} has {total} messages, no index {index}")
            want = None if index is None else index % total
            out = []
            for k, (c, t, raw) in enumerate(reader.messages(connections=conns)):
                if want is None or k == want:
                    out.append((t, reader.deserialize(raw, c.msgtype)))
                if k == want:
                    break
            return out
    except CloudFileError:
        raise
    except Exception as exc:  # rosbags raises its own reader errors for damaged bags
        raise CloudFileError(f"{bag}: unreadable rosbag2 ({exc})") from None


def read_rosbag2_cloud(bag: str | Path, topic: str, index: int = 0) -> dict[str, NDArray]:
    """Fields of message ``index`` of a PointCloud2 ``topic`` (plus ``stamp_ns`` (1,) int64)."""
    ((_, msg),) = read_rosbag2_messages(bag, topic, index)
    if getattr(msg, "__msgtype__", "") != "sensor_msgs/msg/PointCloud2":
        raise CloudFileError(f"{bag}:{topic} is {msg.__msgtype__}, not PointCloud2")
    out = decode_pointcloud2(msg)
    st = msg.header.stamp
    out["stamp_ns"] = np.array([st.sec * 1_000_000_000 + st.nanosec], np.int64)
    return out


# --------------------------------------------------------------------------- PCD, PLY, NPZ
def read_pcd(path: str | Path) -> dict[str, NDArray]:
    """Fields of a PCD file (any encoding ``pypcd4`` reads) as (N,) arrays."""
    pypcd4 = _need("pypcd4", "pypcd4", "PCD files")
    try:
        pc = pypcd4.PointCloud.from_path(Path(path))
    except Exception as exc:  # pypcd4 raises plain exceptions for malformed headers
        raise CloudFileError(f"{path}: unreadable PCD ({exc})") from None
    data = pc.pc_data
    return {name: np.ascontiguousarray(data[name]) for name in data.dtype.names}


def write_pcd(path: str | Path, columns: dict[str, NDArray]) -> Path:
    """Write (N,) columns (``x``, ``y``, ``z`` first) as a binary PCD file; return the path."""
    pypcd4 = _need("pypcd4", "pypcd4", "PCD files")
    names = list(columns)
    arrays = [np.asarray(columns[k]).reshape(-1) for k in names]
    if len({len(a) for a in arrays}) > 1:
        raise CloudFileError(f"PCD columns differ in length: {[len(a) for a in arrays]}")
    arrays = [a.astype(np.uint8) if a.dtype == bool else a for a in arrays]
    pc = pypcd4.PointCloud.from_points(arrays, names, [a.dtype.type for a in arrays])
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    pc.save(p)
    return p


def read_ply(path: str | Path) -> dict[str, NDArray]:
    """Vertex properties of a PLY file (ascii or binary, scalar properties) as (N,) arrays."""
    raw = Path(path).read_bytes()
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise CloudFileError(f"{path}: not a PLY file (no 'ply' ... 'end_header' header)")
    header = raw[:end].decode("ascii", "replace").splitlines()
    body = raw[raw.index(b"\n", end) + 1:]
    fmt, n, props, in_vertex, seen = "", 0, [], False, False
    for line in header:
        words = line.split()
        if not words:
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            in_vertex = words[1] == "vertex"
            if in_vertex:
                n, seen = int(words[2]), True
            elif not seen:
                raise CloudFileError(f"{path}: PLY element {words[1]!r} before 'vertex'")
        elif words[0] == "property" and in_vertex:
            if words[1] == "list" or words[1] not in _PLY_TYPES:
                raise CloudFileError(f"{path}: PLY vertex property {' '.join(words[1:])!r} "
                                     "is not a scalar type")
            props.append((words[2], _PLY_TYPES[words[1]]))
    if not seen:
        raise CloudFileError(f"{path}: PLY has no vertex element")
    if fmt == "ascii":
        table = np.loadtxt(body.decode("ascii").splitlines()[:n], ndmin=2) if n else \
            np.zeros((0, len(props)))
        return {name: table[:, i].astype(t) for i, (name, t) in enumerate(props)}
    order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(fmt)
    if order is None:
        raise CloudFileError(f"{path}: unknown PLY format {fmt!r}")
    dt = np.dtype([(name, order + t) for name, t in props])
    if len(body) < n * dt.itemsize:
        raise CloudFileError(f"{path}: PLY body holds {len(body)} bytes, {n} vertices need "
                             f"{n * dt.itemsize}")
    arr = np.frombuffer(body, dtype=dt, count=n)
    return {name: arr[name].astype(arr[name].dtype.newbyteorder("=")) for name in dt.names}


def read_npz(path: str | Path) -> dict[str, NDArray]:
    """Arrays of an NPZ cloud: ``xyz`` (N,3) (or ``points``) is split into ``x``, ``y``, ``z``."""
    try:
        with np.load(Path(path), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise CloudFileError(f"{path}: unreadable NPZ ({exc})") from None
    key = "xyz" if "xyz" in arrays else "points" if "points" in arrays else None
    if key is not None:
        xyz = arrays.pop(key)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise CloudFileError(f"{path}: {key} must have shape (N, 3), got {xyz.shape}")
        arrays = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], **arrays}
    return arrays


def read_fields(spec: str | Path) -> dict[str, NDArray]:
    """The fields of a cloud spec (see the module docstring) as arrays."""
    s = str(spec)
    m = _BAG_SPEC.match(s)
    if m is not None and not Path(s).exists():
        return read_rosbag2_cloud(m["bag"], m["topic"], int(m["index"] or 0))
    path = Path(s)
    if not path.is_file():
        raise CloudFileError(f"{s}: no such file")
    suffix = path.suffix.lower()
    readers: dict[str, Callable[[Path], dict[str, NDArray]]] = {
        ".pcd": read_pcd, ".ply": read_ply, ".npz": read_npz}
    if suffix not in readers:
        raise CloudFileError(f"{s}: unknown cloud format {suffix!r} (PCD, PLY, NPZ, or "
                             "BAG:/topic[:index])")
    return readers[suffix](path)


def load_cloud(spec: str | Path, warn: Callable[[str], None] | None = None) -> LoadedCloud:
    """Read a cloud spec into xyz + intensity, checking fields, shapes and NaN.

    A missing intensity field is replaced by ``DEFAULT_INTENSITY`` and NaN/inf rows are
    dropped; each repair is reported through ``warn`` (default: a line on stderr) and in
    ``notes``. Raises :class:`CloudFileError` on missing ``x``/``y``/``z``, fields of different
    lengths, or a cloud with no finite point.
    """
    say = warn if warn is not None else (lambda line: print(line, file=sys.stderr))
    fields = {k: v for k, v in read_fields(spec).items() if k != "stamp_ns"}
    missing = [k for k in ("x", "y", "z") if k not in fields]
    if missing:
        raise CloudFileError(f"{spec}: no field(s) {', '.join(missing)} (has: "
                             f"{', '.join(fields) or 'none'})")
    lengths = {k: np.shape(v) for k, v in fields.items()}
    n = len(fields["x"])
    bad = {k: s for k, s in lengths.items() if len(s) != 1 or s[0] != n}
    if bad:
        raise CloudFileError(f"{spec}: fields must all have shape ({n},); got {bad}")
    notes: list[str] = []
    xyz = np.stack([np.asarray(fields[k], np.float64) for k in ("x", "y", "z")], axis=1)
    if "intensity" in fields:
        inten = np.asarray(fields["intensity"], np.float32)
    else:
        notes.append(f"{spec}: no intensity field; using a constant {DEFAULT_INTENSITY:g}")
        inten = np.full(n, DEFAULT_INTENSITY, np.float32)
    ok = np.isfinite(xyz).all(axis=1) & np.isfinite(inten)
    if n and not ok.any():
        raise CloudFileError(f"{spec}: all {n} points are NaN/inf")
    if not ok.all():
        notes.append(f"{spec}: dropped {int((~ok).sum())} of {n} points with NaN/inf values")
        xyz, inten = xyz[ok], inten[ok]
        fields = {k: np.asarray(v)[ok] for k, v in fields.items()}
    for line in notes:
        say(f"warning: {line}")
    return LoadedCloud(xyz, inten, fields, str(spec), notes)


# --------------------------------------------------------------------------- poses
def read_pose(path: str | Path | None, name: str = "pose") -> NDArray[np.float64]:
    """A (4,4) float64 rigid transform from a file, or the identity for None.

    Formats: ``.npy`` (a (4,4) array), ``.json`` (a nested list, or an object with key
    ``T`` / ``matrix`` / ``pose``), anything else as whitespace/comma-separated text (4 rows
    of 4 numbers, ``#`` comments allowed).
    """
    if path is None:
        return np.eye(4)
    p = Path(path)
    if not p.is_file():
        raise CloudFileError(f"{name} {p}: no such file")
    try:
        if p.suffix.lower() == ".npy":
            T = np.load(p, allow_pickle=False)
        elif p.suffix.lower() == ".json":
            obj = json.loads(p.read_text(encoding="utf-8"))
            if isinstance(obj, dict):
                key = next((k for k in ("T", "matrix", "pose") if k in obj), None)
                if key is None:
                    raise CloudFileError(f"{name} {p}: JSON object needs a key T, matrix or pose")
                obj = obj[key]
            T = np.asarray(obj, dtype=np.float64)
        else:
            text = p.read_text(encoding="utf-8").replace(",", " ")
            T = np.loadtxt(text.splitlines(), ndmin=2)
    except CloudFileError:
        raise
    except (ValueError, OSError) as exc:
        raise CloudFileError(f"{name} {p}: unreadable ({' '.join(str(exc).split())})") from None
    try:
        return check_pose(T, f"{name} {p}")
    except LaserSAMError as exc:
        raise CloudFileError(str(exc)) from None
