"""``--compress draco|meshopt``: a written GLB's geometry compressed for the web.

:func:`compress_gltf` takes the JSON and binary chunk that :func:`autorig.io.gltf.write_rigged_glb`
builds (tightly packed views, one accessor per view, no sparse accessors) and returns new
ones; the caller writes them atomically. Nodes, skins, materials and images are unchanged.

* ``draco`` (``KHR_draco_mesh_compression``, Google's encoder through PyPI ``DracoPy``):
  each triangle primitive becomes one Draco stream. Positions are quantized to
  :data:`DRACO_POSITION_BITS` bits over the primitive's extent (a step of 1/16383 of it),
  normals to 10 and the first UV set to 12 bits; joints, weights, colours and further UV
  sets are generic attributes, stored exactly. Draco may reorder and split vertices, so
  the accessors take the counts it decodes to. Animations and inverse bind matrices stay
  plain (Draco compresses meshes only).
* ``meshopt`` (``EXT_meshopt_compression``, :mod:`autorig.io.meshopt_encode`): every
  vertex attribute, index list, inverse bind matrix and animation sampler view is
  compressed losslessly; each primitive's vertices are first renumbered in the order its
  triangles use them (so the index codec mostly sees new or recent vertices). The
  uncompressed layout lives in a fallback buffer with no data, as the extension
  specifies, and the extension is required.
"""
from __future__ import annotations

import numpy as np

COMPRESSIONS = ("draco", "meshopt")
#: Draco's position quantization: 1/16383 of a primitive's largest extent, far below the
#: 1e-3 of the character's height that a rig is checked to.
DRACO_POSITION_BITS = 14
DRACO_NORMAL_BITS = 10
DRACO_TEXCOORD_BITS = 12

_FLOAT, _UBYTE, _USHORT, _UINT = 5126, 5121, 5123, 5125
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_DTYPE = {5126: np.float32, 5121: np.uint8, 5123: np.uint16, 5125: np.uint32, 5120: np.int8, 5122: np.int16}


def compress_gltf(doc: dict, blob: bytes, method: str) -> tuple[dict, bytes]:
    """(glTF JSON, GLB binary chunk) -> the same asset with ``method`` applied (a new dict)."""
    import copy

    if method not in COMPRESSIONS:
        raise ValueError(f"unknown compression {method!r}; choose from {', '.join(COMPRESSIONS)}")
    doc = copy.deepcopy(doc)
    views = [bytes(blob[v.get("byteOffset", 0): v.get("byteOffset", 0) + v["byteLength"]]) for v in doc["bufferViews"]]
    if method == "draco":
        return _draco(doc, views)
    return _meshopt(doc, views)


def _array(doc: dict, views: list[bytes], i: int) -> np.ndarray:
    a = doc["accessors"][i]
    dt = np.dtype(_DTYPE[a["componentType"]])
    nc = _NCOMP[a["type"]]
    data = np.frombuffer(views[a["bufferView"]], dtype=dt, count=int(a["count"]) * nc,
                         offset=int(a.get("byteOffset", 0)))
    return data.reshape(int(a["count"]), nc)


def _set_view(doc: dict, views: list[bytes], i: int, arr: np.ndarray) -> None:
    views[doc["accessors"][i]["bufferView"]] = np.ascontiguousarray(arr).tobytes()


def _require(doc: dict, name: str) -> None:
    for key in ("extensionsUsed", "extensionsRequired"):
        lst = doc.setdefault(key, [])
        if name not in lst:
            lst.append(name)


def _pack(doc: dict, views: list[bytes]) -> tuple[dict, bytes]:
    """Lay out the views still used into one buffer (4-byte aligned); drop the others."""
    used = {a["bufferView"] for a in doc.get("accessors", []) if "bufferView" in a}
    used |= {im["bufferView"] for im in doc.get("images", []) if "bufferView" in im}
    for m in doc.get("meshes", []):
        for p in m["primitives"]:
            ext = (p.get("extensions") or {}).get("KHR_draco_mesh_compression")
            if ext:
                used.add(ext["bufferView"])
    remap, new_views, parts, off = {}, [], [], 0
    for i, v in enumerate(doc["bufferViews"]):
        if i not in used:
            continue
        remap[i] = len(new_views)
        data = views[i]
        if data is not None and v.get("buffer", 0) == 0:
            pad = (-off) % 4
            parts.append(bytes(pad))
            off += pad
            v["byteOffset"] = off
            v["byteLength"] = len(data)
            parts.append(data)
            off += len(data)
        new_views.append(v)
    doc["bufferViews"] = new_views
    for a in doc.get("accessors", []):
        if "bufferView" in a:
            a["bufferView"] = remap[a["bufferView"]]
    for im in doc.get("images", []):
        if "bufferView" in im:
            im["bufferView"] = remap[im["bufferView"]]
    for m in doc.get("meshes", []):
        for p in m["primitives"]:
            ext = (p.get("extensions") or {}).get("KHR_draco_mesh_compression")
            if ext:
                ext["bufferView"] = remap[ext["bufferView"]]
    blob = b"".join(parts)
    blob += bytes((-len(blob)) % 4)
    doc["buffers"][0]["byteLength"] = len(blob)
    return doc, blob


# ---------------------------------------------------------------------------- Draco


def _draco(doc: dict, views: list[bytes]) -> tuple[dict, bytes]:
    import DracoPy

    for m in doc.get("meshes", []):
        for p in m["primitives"]:
            if p.get("mode", 4) != 4 or "indices" not in p or "POSITION" not in p["attributes"]:
                continue
            attrs = p["attributes"]
            faces = _array(doc, views, p["indices"]).reshape(-1, 3).astype(np.uint32)
            pos = _array(doc, views, attrs["POSITION"]).astype(np.float32)
            kwargs, generic, order = {}, {}, {}
            for k, (name, acc) in enumerate(sorted(attrs.items())):
                if name == "POSITION":
                    continue
                arr = _array(doc, views, acc)
                if name == "NORMAL":
                    kwargs.update(normals=arr.astype(np.float64), normal_quantization_bits=DRACO_NORMAL_BITS)
                elif name == "TEXCOORD_0" and arr.dtype == np.float32:
                    kwargs.update(tex_coord=arr.astype(np.float64), tex_coord_quantization_bits=DRACO_TEXCOORD_BITS)
                else:
                    generic[k] = np.ascontiguousarray(arr)
                    order[name] = k
            blob = DracoPy.encode(pos, faces, quantization_bits=DRACO_POSITION_BITS, compression_level=7,
                                  generic_attributes=generic or None, **kwargs)
            dec = DracoPy.decode(blob)
            by_type = {a["attribute_type"]: a["unique_id"] for a in dec.attributes if a["attribute_type"] != 4}
            generic_ids = {a["unique_id"] for a in dec.attributes if a["attribute_type"] == 4}
            if not set(order.values()) <= generic_ids:  # the ids the extension will name must be the stream's
                raise RuntimeError(f"Draco kept generic attributes {sorted(generic_ids)}, not {sorted(order.values())}")
            ids = dict(order)
            ids["POSITION"] = by_type[0]
            if "normals" in kwargs:
                ids["NORMAL"] = by_type[1]
            if "tex_coord" in kwargs:
                ids["TEXCOORD_0"] = by_type[3]
            n_points = len(dec.points)
            for name, acc in attrs.items():
                a = doc["accessors"][acc]
                a.pop("bufferView", None)
                a.pop("byteOffset", None)
                a["count"] = n_points
            decoded = np.asarray(dec.points, dtype=np.float32).reshape(-1, 3)
            pa = doc["accessors"][attrs["POSITION"]]
            pa["min"] = [float(x) for x in decoded.min(axis=0)]
            pa["max"] = [float(x) for x in decoded.max(axis=0)]
            ia = doc["accessors"][p["indices"]]
            ia.pop("bufferView", None)
            ia.pop("byteOffset", None)
            dfaces = np.asarray(dec.faces).reshape(-1)
            ia["count"] = int(len(dfaces))
            if "min" in ia:
                ia["min"], ia["max"] = [int(dfaces.min())], [int(dfaces.max())]
            ia["componentType"] = _UINT if n_points > 0xFFFF else _USHORT
            doc["bufferViews"].append({"buffer": 0, "byteOffset": 0, "byteLength": len(blob)})
            views.append(blob)
            p.setdefault("extensions", {})["KHR_draco_mesh_compression"] = {
                "bufferView": len(doc["bufferViews"]) - 1, "attributes": {k: int(v) for k, v in sorted(ids.items())}}
    _require(doc, "KHR_draco_mesh_compression")
    return _pack(doc, views)


# ---------------------------------------------------------------------------- meshopt


def _first_use_order(faces: np.ndarray, n: int) -> np.ndarray:
    """(n,) old vertex index of each new one: vertices in the order the index list first
    uses them, unused ones last."""
    seen = np.full(n, len(faces), np.int64)
    np.minimum.at(seen, faces, np.arange(len(faces)))
    return np.argsort(seen, kind="stable")


def _meshopt(doc: dict, views: list[bytes]) -> tuple[dict, bytes]:
    from autorig.io.meshopt_encode import encode_index_buffer, encode_vertex_buffer

    triangle_views = {}
    uses: dict[int, int] = {}
    for m in doc.get("meshes", []):
        for p in m["primitives"]:
            for acc in [*p["attributes"].values(), p.get("indices")]:
                if acc is not None:
                    uses[acc] = uses.get(acc, 0) + 1
    for m in doc.get("meshes", []):
        for p in m["primitives"]:
            if p.get("mode", 4) != 4 or "indices" not in p:
                continue
            idx = _array(doc, views, p["indices"]).reshape(-1)
            if idx.dtype.itemsize in (2, 4):  # the codec's index sizes
                triangle_views[doc["accessors"][p["indices"]]["bufferView"]] = idx.dtype.itemsize
            if any(uses[acc] > 1 for acc in [*p["attributes"].values(), p["indices"]]):
                continue  # shared with another primitive: renumbering would break that one
            accs = list(p["attributes"].values())
            n = int(doc["accessors"][accs[0]]["count"])
            order = _first_use_order(idx.astype(np.int64), n)
            new_of_old = np.empty(n, np.int64)
            new_of_old[order] = np.arange(n)
            for acc in accs:
                _set_view(doc, views, acc, _array(doc, views, acc)[order])
            _set_view(doc, views, p["indices"], new_of_old[idx].astype(idx.dtype))
    users: dict[int, list[dict]] = {}
    for a in doc.get("accessors", []):
        if "bufferView" in a:
            users.setdefault(a["bufferView"], []).append(a)
    fallback_size = 0
    out_views: list[bytes | None] = list(views)
    for i, v in enumerate(doc["bufferViews"]):
        accs = users.get(i, [])
        if len(accs) != 1 or accs[0].get("byteOffset", 0) or "sparse" in accs[0]:
            continue  # images and anything not one whole accessor stay as they are
        a = accs[0]
        count = int(a["count"])
        if not count:
            continue
        if i in triangle_views and count % 3 == 0:
            stride, mode = triangle_views[i], "TRIANGLES"
            data = encode_index_buffer(np.frombuffer(views[i], np.uint16 if stride == 2 else np.uint32))
        else:
            stride = np.dtype(_DTYPE[a["componentType"]]).itemsize * _NCOMP[a["type"]]
            if stride % 4 or stride > 256 or len(views[i]) != stride * count:
                continue
            mode = "ATTRIBUTES"
            data = encode_vertex_buffer(np.frombuffer(views[i], np.uint8).reshape(count, stride))
        fallback_size += (-fallback_size) % 4
        ext = {"buffer": 0, "byteOffset": 0, "byteLength": len(data), "byteStride": stride, "count": count,
               "mode": mode}
        # The view itself now points into the fallback buffer (1), which holds no data;
        # the compressed bytes get their own view-less place in buffer 0, laid out below.
        v.update(buffer=1, byteOffset=fallback_size, byteLength=len(views[i]))
        v.setdefault("extensions", {})["EXT_meshopt_compression"] = ext
        fallback_size += len(views[i])
        out_views[i] = data
    # Buffer 0: the compressed streams and the views left plain, 4-byte aligned.
    parts, off = [], 0
    for i, v in enumerate(doc["bufferViews"]):
        ext = (v.get("extensions") or {}).get("EXT_meshopt_compression")
        data = out_views[i]
        pad = (-off) % 4
        parts.append(bytes(pad))
        off += pad
        if ext is not None:
            ext["byteOffset"] = off
        else:
            v["byteOffset"] = off
        parts.append(data)
        off += len(data)
    blob = b"".join(parts)
    blob += bytes((-len(blob)) % 4)
    doc["buffers"] = [{"byteLength": len(blob)},
                      {"byteLength": fallback_size, "extensions": {"EXT_meshopt_compression": {"fallback": True}}}]
    _require(doc, "EXT_meshopt_compression")
    return doc, blob
