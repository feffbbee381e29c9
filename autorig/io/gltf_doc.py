"""glTF 2.0 buffers and accessors, with the compression and quantization extensions.

One reader for every glTF consumer in autorig: the mesh reader
(:mod:`autorig.io.scene_mesh`) and the rigged-character reader
(:func:`autorig.io.gltf.read_rigged_gltf`, hence the training data) both get their
arrays from :meth:`GltfDocument.accessor`, so a file one of them reads the other reads
the same way.

Decoded here:

* ``KHR_draco_mesh_compression``: a primitive's compressed geometry, decoded by Google's
  Draco decoder (PyPI ``DracoPy``) into the accessors the primitive names; indices and
  attributes of that primitive are then read like any others.
* ``EXT_meshopt_compression``: compressed buffer views (:mod:`autorig.io.meshopt_decode`);
  fallback buffers without data are never read.
* ``KHR_mesh_quantization``: integer attributes; ``normalized`` ones are dequantized by
  the accessor rules of the glTF 2.0 specification (3.11, "Animations"/"Meshes":
  ``f = max(c / (2^(b-1) - 1), -1)`` signed, ``f = c / (2^b - 1)`` unsigned).
  Non-normalized integer positions are returned as integers; the node or skin
  transform that the quantizer wrote restores their scale, as in any viewer.
* ``EXT_texture_webp`` and image formats: the bytes are returned by
  :meth:`GltfDocument.image_bytes`; the look code decides what to keep.

A file whose ``extensionsRequired`` names something not in :data:`READABLE_REQUIRED`
raises :class:`UnsupportedExtensionError` naming it, before any geometry is read (so
it never surfaces later as a misleading "degenerate mesh").
"""
from __future__ import annotations

import base64
import hashlib
import json
import struct
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from autorig.errors import InputError

_FLOAT, _UBYTE, _USHORT, _UINT, _BYTE, _SHORT = 5126, 5121, 5123, 5125, 5120, 5122
NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
DTYPE = {_FLOAT: np.float32, _UBYTE: np.uint8, _USHORT: np.uint16, _UINT: np.uint32, _BYTE: np.int8,
         _SHORT: np.int16}

#: Extensions a file may *require* and still be read fully. Material and texture
#: extensions change only how the surface looks, which the rig does not depend on; the
#: look code keeps what it understands and says what it dropped.
READABLE_REQUIRED = frozenset({
    "KHR_draco_mesh_compression",
    "EXT_meshopt_compression",
    "KHR_mesh_quantization",
    "EXT_texture_webp",
    "KHR_texture_basisu",
    "KHR_materials_unlit",
    "KHR_materials_emissive_strength",
})


#: Decoded meshopt views of the last files read, keyed by a hash of the file: the mesh
#: reader and the rig reader open the same file one after the other (``autorig info``,
#: the dataset builder), and decoding is most of their reading time on a compressed GLB.
#: Values are immutable bytes, so sharing them between documents is safe.
_DECODED: dict[bytes, dict[int, bytes]] = {}
_DECODED_FILES = 2


class UnsupportedExtensionError(InputError):
    """The file requires a glTF extension that autorig cannot decode."""


def _dequantize(raw: np.ndarray) -> np.ndarray:
    """Normalized integer components -> float64 (glTF 2.0 accessor rules)."""
    info = np.iinfo(raw.dtype)
    if info.min < 0:
        return np.maximum(raw.astype(np.float64) / float(info.max), -1.0)
    return raw.astype(np.float64) / float(info.max)


class GltfDocument:
    """A parsed glTF/GLB: ``j`` (the JSON), ``path``, and decoded views and accessors.

    Raises (constructor):
        InputError: not glTF 2.0, a truncated GLB, a missing buffer file.
        UnsupportedExtensionError: ``extensionsRequired`` names an extension not in
            :data:`READABLE_REQUIRED`.
    """

    def __init__(self, path: str | Path):
        self.path = path = Path(path)
        raw = path.read_bytes()
        bin_chunk = None
        if raw[:4] == b"glTF":
            if len(raw) < 20:
                raise InputError(f"{path}: truncated GLB")
            _, version, total = struct.unpack_from("<4sII", raw, 0)
            if version != 2:
                raise InputError(f"{path}: GLB version {version} (only glTF 2.0 is supported)")
            off, js = 12, None
            while off + 8 <= min(total, len(raw)):
                ln, kind = struct.unpack_from("<I4s", raw, off)
                chunk = raw[off + 8: off + 8 + ln]
                if kind == b"JSON":
                    js = chunk
                elif kind == b"BIN\x00" and bin_chunk is None:
                    bin_chunk = chunk
                off += 8 + ln
            if js is None:
                raise InputError(f"{path}: GLB without a JSON chunk")
        else:
            js = raw
        try:
            self.j = json.loads(js.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise InputError(f"{path}: not valid glTF JSON ({e})") from None
        if not isinstance(self.j, dict) or str(self.j.get("asset", {}).get("version", "")).split(".")[0] != "2":
            raise InputError(f"{path}: not a glTF 2.0 file")
        missing = [e for e in self.j.get("extensionsRequired", []) or [] if e not in READABLE_REQUIRED]
        if missing:
            raise UnsupportedExtensionError(
                f"{path}: cannot read glTF: it requires the extension{'s' if len(missing) > 1 else ''} "
                f"{', '.join(map(str, missing))}, which autorig does not decode")
        #: per buffer its bytes, or None for a placeholder (an EXT_meshopt_compression
        #: fallback buffer, or a URI-less buffer after the first in a GLB)
        self.buffers: list[bytes | None] = []
        for i, bdesc in enumerate(self.j.get("buffers", [])):
            uri = bdesc.get("uri")
            fallback = bool(((bdesc.get("extensions") or {}).get("EXT_meshopt_compression") or {}).get("fallback"))
            if uri is None:
                if i == 0 and bin_chunk is not None and not fallback:
                    self.buffers.append(bin_chunk)
                elif fallback or i > 0:
                    self.buffers.append(None)
                else:
                    raise InputError(f"{path}: buffer {i} has no data")
            elif uri.startswith("data:"):
                self.buffers.append(base64.b64decode(uri.split(",", 1)[1]))
            else:
                side = path.parent / unquote(uri)
                if not side.is_file():
                    if fallback:
                        self.buffers.append(None)
                        continue
                    raise InputError(f"{path}: missing buffer file {side.name}")
                self.buffers.append(side.read_bytes())
        key = None
        if "EXT_meshopt_compression" in (self.j.get("extensionsUsed") or []):
            h = hashlib.blake2b(raw, digest_size=16)
            for b in self.buffers:  # sidecar .bin files are part of the document
                h.update(b or b"")
            key = h.digest()
        if key is not None and key not in _DECODED:
            while len(_DECODED) >= _DECODED_FILES:
                _DECODED.pop(next(iter(_DECODED)))
            _DECODED[key] = {}
        self._meshopt_views: dict[int, bytes] = _DECODED[key] if key is not None else {}
        self._views: dict[int, bytes] = {}
        #: accessor -> the Draco primitive that defines it (mesh, primitive)
        self._draco_of: dict[int, tuple[int, int]] = {}
        self._decoded: dict[int, np.ndarray] = {}
        for mi, m in enumerate(self.j.get("meshes", [])):
            for pi, prim in enumerate(m.get("primitives", [])):
                if "KHR_draco_mesh_compression" in (prim.get("extensions") or {}):
                    refs = list(prim.get("attributes", {}).values())
                    if "indices" in prim:
                        refs.append(prim["indices"])
                    for a in refs:
                        self._draco_of[int(a)] = (mi, pi)

    @property
    def extensions_used(self) -> list[str]:
        return [str(e) for e in self.j.get("extensionsUsed", []) or []]

    def buffer_view(self, i: int) -> bytes:
        """The bytes of buffer view ``i``, decompressed when it is meshopt-compressed."""
        i = int(i)
        if i not in self._views:
            v = self.j["bufferViews"][i]
            ext = (v.get("extensions") or {}).get("EXT_meshopt_compression")
            if ext is not None and i in self._meshopt_views:
                out = self._meshopt_views[i]
            elif ext is not None:
                from autorig.io.meshopt_decode import decode_buffer_view

                src = self._buffer(int(ext["buffer"]))
                off = int(ext.get("byteOffset", 0))
                data = src[off: off + int(ext["byteLength"])]
                if len(data) != int(ext["byteLength"]):
                    raise InputError(f"{self.path}: buffer view {i}: compressed data runs past its buffer")
                out = decode_buffer_view(ext, data)
                if len(out) != int(v["byteLength"]):
                    raise InputError(f"{self.path}: buffer view {i}: decodes to {len(out)} bytes, "
                                     f"byteLength says {v['byteLength']}")
                self._meshopt_views[i] = out
            else:
                src = self._buffer(int(v["buffer"]))
                off = int(v.get("byteOffset", 0))
                out = src[off: off + int(v["byteLength"])]
                if len(out) != int(v["byteLength"]):
                    raise InputError(f"{self.path}: buffer view {i} runs past its buffer")
            self._views[i] = bytes(out)
        return self._views[i]

    def _buffer(self, b: int) -> bytes:
        if not 0 <= b < len(self.buffers):
            raise InputError(f"{self.path}: buffer {b} does not exist")
        data = self.buffers[b]
        if data is None:
            raise InputError(f"{self.path}: buffer {b} holds no data (a compression fallback placeholder)")
        return data

    def _decode_draco(self, mi: int, pi: int) -> None:
        """Decode a KHR_draco_mesh_compression primitive into its accessors."""
        prim = self.j["meshes"][mi]["primitives"][pi]
        ext = prim["extensions"]["KHR_draco_mesh_compression"]
        try:
            import DracoPy
        except ImportError:  # a plain dependency; only a broken install lacks it
            raise UnsupportedExtensionError(
                f"{self.path}: KHR_draco_mesh_compression needs the DracoPy package (pip install DracoPy)") from None
        try:
            mesh = DracoPy.decode(self.buffer_view(ext["bufferView"]))
        except Exception as e:  # DracoPy raises its own and ValueError/RuntimeError kinds
            raise InputError(f"{self.path}: mesh {mi} primitive {pi}: Draco data does not decode "
                             f"({type(e).__name__}: {e})") from None
        for name, uid in ext.get("attributes", {}).items():
            acc = prim.get("attributes", {}).get(name)
            if acc is None:
                continue
            att = mesh.get_attribute_by_unique_id(int(uid))
            if att is None:
                raise InputError(f"{self.path}: mesh {mi} primitive {pi}: Draco data has no attribute {uid} ({name})")
            self._decoded[int(acc)] = self._as_accessor(int(acc), np.asarray(att["data"]))
        if "indices" in prim:
            faces = getattr(mesh, "faces", None)
            if faces is None:
                raise InputError(f"{self.path}: mesh {mi} primitive {pi}: Draco data is a point cloud")
            ia = int(prim["indices"])
            self._decoded[ia] = self._as_accessor(ia, np.asarray(faces).reshape(-1, 1))

    def _as_accessor(self, i: int, data: np.ndarray) -> np.ndarray:
        a = self.j["accessors"][i]
        nc = NCOMP[a["type"]]
        dt = np.dtype(DTYPE[a["componentType"]])
        data = data.reshape(len(data), -1)
        if data.shape[1] != nc or len(data) != int(a["count"]):
            raise InputError(f"{self.path}: accessor {i}: Draco decoded {data.shape[0]} x {data.shape[1]} values, "
                             f"the accessor says {a['count']} x {nc}")
        if np.issubdtype(dt, np.integer) and not np.issubdtype(data.dtype, np.integer):
            raise InputError(f"{self.path}: accessor {i}: Draco decoded floats for an integer accessor")
        return data.astype(dt)

    def accessor_raw(self, i: int) -> np.ndarray:
        """(count, ncomp) accessor ``i`` in its stored component type (sparse applied)."""
        i = int(i)
        if i in self._draco_of:
            if i not in self._decoded:
                self._decode_draco(*self._draco_of[i])
            if i in self._decoded:
                return self._decoded[i].copy()
        a = self.j["accessors"][i]
        ctype, count = a["componentType"], int(a["count"])
        nc = NCOMP[a["type"]]
        dt = np.dtype(DTYPE[ctype])
        out = np.zeros((count, nc), dtype=dt)
        if "bufferView" in a:
            bv = self.j["bufferViews"][a["bufferView"]]
            buf = self.buffer_view(a["bufferView"])
            start = int(a.get("byteOffset", 0))
            elem = dt.itemsize * nc
            # Matrix columns of 1- and 2-byte components are padded to 4 bytes (spec 3.6.2.4).
            if a["type"] in ("MAT2", "MAT3") and dt.itemsize < 4:
                rows_n = int(a["type"][3])
                col = -(-rows_n * dt.itemsize // 4) * 4
                elem = col * rows_n
            stride = int(bv.get("byteStride", 0) or elem)
            if count and start + stride * (count - 1) + elem > len(buf):
                raise InputError(f"{self.path}: accessor {i} runs past its buffer view")
            if count:
                rawb = np.frombuffer(buf, dtype=np.uint8, count=stride * (count - 1) + elem, offset=start)
                rows = np.lib.stride_tricks.as_strided(rawb, shape=(count, elem), strides=(stride, 1))
                rows = np.ascontiguousarray(rows)
                if elem != dt.itemsize * nc:  # padded matrix columns
                    rn = int(a["type"][3])
                    col = elem // rn
                    rows = rows.reshape(count, rn, col)[:, :, : rn * dt.itemsize].reshape(count, -1)
                out = rows.view(dt).reshape(count, nc).copy()
        sp = a.get("sparse")
        if sp:
            n = int(sp["count"])
            idx_d = sp["indices"]
            ib = self.buffer_view(idx_d["bufferView"])
            idx = np.frombuffer(ib, dtype=DTYPE[idx_d["componentType"]], count=n,
                                offset=int(idx_d.get("byteOffset", 0))).astype(np.int64)
            vd = sp["values"]
            vb = self.buffer_view(vd["bufferView"])
            vals = np.frombuffer(vb, dtype=dt, count=n * nc, offset=int(vd.get("byteOffset", 0))).reshape(-1, nc)
            if n and (idx.min() < 0 or idx.max() >= count):
                raise InputError(f"{self.path}: accessor {i} has sparse indices out of range")
            out[idx] = vals
        return out

    def accessor(self, i: int) -> np.ndarray:
        """(count, ncomp) accessor ``i``: float64 for float and normalized components
        (dequantized), the stored integers otherwise."""
        a = self.j["accessors"][int(i)]
        raw = self.accessor_raw(i)
        if a["componentType"] == _FLOAT:
            return raw.astype(np.float64)
        if a.get("normalized"):
            return _dequantize(raw)
        return raw

    def image_bytes(self, img: dict) -> bytes | None:
        """An image's bytes (buffer view, data URI or file beside the document), or None."""
        if "bufferView" in img:
            return self.buffer_view(img["bufferView"])
        uri = img.get("uri")
        if not uri:
            return None
        if uri.startswith("data:"):
            return base64.b64decode(uri.split(",", 1)[1])
        p = self.path.parent / unquote(uri)
        return p.read_bytes() if p.is_file() else None
