"""Decoder for glTF's ``EXT_meshopt_compression`` buffer views, written from the
extension's specification (Appendix A "Bitstream" and Appendix B "Filters").

No maintained Python binding of meshoptimizer's decoder installs on this project's
Python (the PyPI candidates are an alpha source release that needs a C++ build, and
packages with no release history); the bitstream is small and fully specified, so it
is decoded here with numpy. The attribute codec is parsed group by group in Python
(its group sizes depend on the data) and the deltas are expanded and summed with
vectorised numpy; the triangle and index codecs are sequential by design.

Public entry point: :func:`decode_buffer_view` (the extension object's ``mode``,
``filter``, ``count`` and ``byteStride`` applied to its compressed bytes).
"""
from __future__ import annotations

import numpy as np

from autorig.errors import InputError

_VERTEX_HEADER = 0xA0
_TRIANGLE_HEADER = 0xE1
_INDEX_HEADER = 0xD1

# Per byte: how many of its 2-bit (4-bit) fields hold the sentinel 3 (15), i.e. how many
# explicit delta bytes follow a 2-bit (4-bit) group.
_SENT2 = [sum((b >> s) & 3 == 3 for s in (0, 2, 4, 6)) for b in range(256)]
_SENT4 = [int(((b >> 4) == 15) + ((b & 15) == 15)) for b in range(256)]


class MeshoptError(InputError):
    """A compressed buffer view that does not follow the bitstream."""


def _unzigzag8(d: np.ndarray) -> np.ndarray:
    """uint8 zigzag codes -> uint8 two's-complement deltas."""
    d = d.astype(np.uint8)
    return (d >> 1) ^ (np.uint8(0) - (d & 1)).astype(np.uint8)


def decode_vertex_buffer(data: bytes, count: int, stride: int) -> bytes:
    """Mode 0 ("ATTRIBUTES"): ``count`` elements of ``stride`` bytes, as raw bytes.

    Raises:
        MeshoptError: wrong header, a stream shorter than its blocks, or a bad stride.
    """
    if stride <= 0 or stride > 256 or stride % 4:
        raise MeshoptError(f"meshopt ATTRIBUTES: byteStride {stride} is not a multiple of 4 up to 256")
    buf = memoryview(data)
    tail = max(stride, 32)
    if len(buf) < 1 + tail or buf[0] != _VERTEX_HEADER:
        head = f"0x{buf[0]:02x}" if len(buf) else "nothing"
        raise MeshoptError(f"meshopt ATTRIBUTES: header {head}, expected 0xa0 (a newer codec version?)")
    end = len(buf) - tail
    if count == 0:
        return b""
    baseline = np.frombuffer(data, np.uint8, count=stride, offset=len(buf) - stride)
    max_block = min((8192 // stride) & ~15, 256)
    raw = np.frombuffer(data, np.uint8)
    padded = np.concatenate([raw, np.zeros(32, np.uint8)])  # reads past a group's end stay in range
    # Payload size of a 2-bit (4-bit) group starting at each byte: its 4 (8) packed bytes
    # plus one explicit byte per sentinel among them.
    s2 = np.asarray(_SENT2, np.int64)[padded]
    s4 = np.asarray(_SENT4, np.int64)[padded]
    c2, c4 = np.concatenate([[0], np.cumsum(s2)]), np.concatenate([[0], np.cumsum(s4)])
    n_all = len(raw)
    size1 = (4 + c2[4: n_all + 4] - c2[:n_all]).tolist()
    size2 = (8 + c4[8: n_all + 8] - c4[:n_all]).tolist()
    modes: list[int] = []
    offsets: list[int] = []
    blocks: list[tuple[int, int]] = []  # (first element, elements) per attribute block
    p = 1
    done = 0
    while done < count:
        n = min(count - done, max_block)
        groups = (n + 15) // 16
        hbytes = (groups + 3) // 4
        blocks.append((done, n))
        for _ in range(stride):
            if p + hbytes > end:
                raise MeshoptError("meshopt ATTRIBUTES: the stream ends inside a block")
            bm = [(h >> k) & 3 for h in buf[p: p + hbytes] for k in (0, 2, 4, 6)][:groups]
            p += hbytes
            for m in bm:
                offsets.append(p)
                if m == 1:
                    p += size1[p] if p < n_all else 4
                elif m == 2:
                    p += size2[p] if p < n_all else 8
                elif m == 3:
                    p += 16
            if p > end:
                raise MeshoptError("meshopt ATTRIBUTES: the stream ends inside a block")
            modes.extend(bm)
        done += n
    if p != end:
        raise MeshoptError(f"meshopt ATTRIBUTES: {end - p} bytes left over before the tail")
    # Where each group's 16 deltas land: its first element, byte column and block end,
    # in the order the groups were read (block, column, group).
    g_elem, g_col, g_end = [], [], []
    for first, n in blocks:
        groups = (n + 15) // 16
        g_elem.append(np.tile(first + 16 * np.arange(groups), stride))
        g_col.append(np.repeat(np.arange(stride), groups))
        g_end.append(np.full(groups * stride, first + n))
    modes_a = np.asarray(modes, np.int64)
    off_a = np.asarray(offsets, np.int64)
    codes = np.zeros((len(modes), 16), np.uint8)
    lanes = np.arange(16)
    for m, bits in ((1, 2), (2, 4)):
        sel = np.flatnonzero(modes_a == m)
        if not len(sel):
            continue
        per_byte = 8 // bits
        nb = 16 // per_byte
        packed = padded[off_a[sel, None] + np.arange(nb)]  # (G, nb)
        shifts = (8 - bits) - bits * np.arange(per_byte)  # first delta in the high bits
        vals = (packed[:, :, None] >> shifts.astype(np.uint8)) & ((1 << bits) - 1)
        vals = vals.reshape(len(sel), 16)
        sentinel = vals == (1 << bits) - 1
        k = np.cumsum(sentinel, axis=1) - 1  # which explicit byte a sentinel takes
        explicit = padded[off_a[sel, None] + nb + np.maximum(k, 0)]
        codes[sel] = np.where(sentinel, explicit, vals).astype(np.uint8)
    sel = np.flatnonzero(modes_a == 3)
    if len(sel):
        codes[sel] = padded[off_a[sel, None] + lanes]
    deltas = np.zeros((((count + 255) // 256) * 256 + 16, stride), np.uint8)
    rows = np.concatenate(g_elem)[:, None] + lanes
    cols = np.broadcast_to(np.concatenate(g_col)[:, None], rows.shape)
    # The last group of a block may run past the block's end: those lanes are padding
    # and would land on the next block's first elements.
    keep = rows < np.concatenate(g_end)[:, None]
    deltas[rows[keep], cols[keep]] = _unzigzag8(codes)[keep]
    out = np.cumsum(np.concatenate([baseline[None], deltas[:count]]), axis=0, dtype=np.uint8)[1:]
    return out.tobytes()


def _leb128(buf, p: int) -> tuple[int, int]:
    v = 0
    shift = 0
    while True:
        if p >= len(buf):
            raise MeshoptError("meshopt: a varint runs past the stream")
        b = buf[p]
        p += 1
        v |= (b & 0x7F) << shift
        if b < 0x80:
            return v, p
        shift += 7
        if shift > 35:
            raise MeshoptError("meshopt: a varint is longer than 32 bits")


def decode_index_buffer(data: bytes, count: int, index_size: int) -> np.ndarray:
    """Mode 1 ("TRIANGLES"): (count,) uint32 indices of a triangle list."""
    if count % 3:
        raise MeshoptError(f"meshopt TRIANGLES: count {count} is not a multiple of 3")
    buf = bytes(data)
    tri_count = count // 3
    if len(buf) < 1 + tri_count + 16 or buf[0] != _TRIANGLE_HEADER:
        raise MeshoptError(f"meshopt TRIANGLES: header 0x{buf[0] if buf else 0:02x}, expected 0xe1")
    codeaux = buf[len(buf) - 16:]
    codes = buf[1: 1 + tri_count]
    dp = 1 + tri_count
    data_end = len(buf) - 16
    out = [0] * count
    ef_a = [0] * 16
    ef_b = [0] * 16
    vf = [0] * 16
    eo = 0  # next write slot of the edge FIFO
    vo = 0
    nxt = 0
    last = 0
    M = 0xFFFFFFFF

    for t, code in enumerate(codes):
        hi, lo = code >> 4, code & 15
        if hi < 15:
            e = (eo - 1 - hi) & 15
            a, b = ef_a[e], ef_b[e]
            if lo == 0:
                c = nxt
                nxt += 1
                vf[vo] = c
                vo = (vo + 1) & 15
            elif lo < 13:
                c = vf[(vo - 1 - lo) & 15]
            elif lo < 15:
                c = last = (last + (-1 if lo == 13 else 1)) & M
                vf[vo] = c
                vo = (vo + 1) & 15
            else:
                v, dp = _leb128(buf, dp)
                c = last = (last + ((~(v >> 1)) if v & 1 else (v >> 1))) & M
                vf[vo] = c
                vo = (vo + 1) & 15
            ef_a[eo], ef_b[eo] = c, b
            eo = (eo + 1) & 15
            ef_a[eo], ef_b[eo] = a, c
            eo = (eo + 1) & 15
        else:
            if lo < 14:
                zw = codeaux[lo]
                explicit_a = False
            else:
                if dp >= data_end:
                    raise MeshoptError("meshopt TRIANGLES: the stream ends inside its data")
                zw = buf[dp]
                dp += 1
                explicit_a = lo == 15
                if zw == 0:
                    nxt = 0
            z, w = zw >> 4, zw & 15
            if explicit_a:
                v, dp = _leb128(buf, dp)
                a = last = (last + ((~(v >> 1)) if v & 1 else (v >> 1))) & M
            else:
                a = nxt
                nxt += 1
            refs = []
            for sel in (z, w):
                if sel == 0:
                    x = nxt
                    nxt += 1
                    refs.append((x, True))
                elif sel < 15:  # vertex FIFO entry sel - 1, 0 the most recent
                    refs.append((vf[(vo - sel) & 15], False))
                else:
                    v, dp = _leb128(buf, dp)
                    x = last = (last + ((~(v >> 1)) if v & 1 else (v >> 1))) & M
                    refs.append((x, True))
            (b, push_b), (c, push_c) = refs
            for ea, eb in ((b, a), (c, b), (a, c)):
                ef_a[eo], ef_b[eo] = ea, eb
                eo = (eo + 1) & 15
            vf[vo] = a
            vo = (vo + 1) & 15
            if push_b:
                vf[vo] = b
                vo = (vo + 1) & 15
            if push_c:
                vf[vo] = c
                vo = (vo + 1) & 15
        out[3 * t], out[3 * t + 1], out[3 * t + 2] = a, b, c
    if dp != data_end:
        raise MeshoptError(f"meshopt TRIANGLES: {data_end - dp} bytes of data left over")
    res = np.asarray(out, dtype=np.uint64)
    if index_size == 2 and len(res) and res.max() > 0xFFFF:
        raise MeshoptError("meshopt TRIANGLES: an index does not fit the 2-byte stride")
    return res.astype(np.uint32)


def decode_index_sequence(data: bytes, count: int, index_size: int) -> np.ndarray:
    """Mode 2 ("INDICES"): (count,) uint32 indices of any topology."""
    buf = bytes(data)
    if len(buf) < 1 + 4 or buf[0] != _INDEX_HEADER:
        raise MeshoptError(f"meshopt INDICES: header 0x{buf[0] if buf else 0:02x}, expected 0xd1")
    last = [0, 0]
    out = [0] * count
    p = 1
    end = len(buf) - 4
    for i in range(count):
        v, p = _leb128(buf, p)
        base = v & 1
        d = (~(v >> 2)) if v & 2 else (v >> 2)
        last[base] = (last[base] + d) & 0xFFFFFFFF
        out[i] = last[base]
    if p != end:
        raise MeshoptError(f"meshopt INDICES: {end - p} bytes left over")
    return np.asarray(out, dtype=np.uint32)


def filter_octahedral(raw: np.ndarray) -> np.ndarray:
    """(n, 4) int8 or int16 octahedral codes -> (n, 4) same type: unit vector + w."""
    info = np.iinfo(raw.dtype)
    x = raw[:, 0].astype(np.float64)
    y = raw[:, 1].astype(np.float64)
    one = raw[:, 2].astype(np.float64)
    one = np.where(one == 0, 1.0, one)
    x, y = x / one, y / one
    z = 1.0 - np.abs(x) - np.abs(y)
    t = np.minimum(z, 0.0)
    x = x - np.copysign(t, x)
    y = y - np.copysign(t, y)
    ln = np.sqrt(x * x + y * y + z * z)
    ln = np.where(ln > 0, ln, 1.0)
    out = raw.copy()
    for k, c in enumerate((x, y, z)):
        out[:, k] = np.round(c / ln * info.max).astype(raw.dtype)
    return out


def filter_quaternion(raw: np.ndarray) -> np.ndarray:
    """(n, 4) int16 max-component codes -> (n, 4) int16 normalised quaternions."""
    r = 1.0 / np.sqrt(2.0)
    one = (raw[:, 3].astype(np.int32) | 3).astype(np.float64)
    xyz = raw[:, :3].astype(np.float64) / one[:, None] * r
    w = np.sqrt(np.maximum(0.0, 1.0 - (xyz * xyz).sum(axis=1)))
    maxc = raw[:, 3].astype(np.int32) & 3
    out = np.zeros_like(raw)
    rows = np.arange(len(raw))
    for k in range(3):
        out[rows, (maxc + 1 + k) % 4] = np.round(xyz[:, k] * 32767.0).astype(np.int16)
    out[rows, maxc] = np.round(w * 32767.0).astype(np.int16)
    return out


def filter_exponential(raw: np.ndarray) -> np.ndarray:
    """int32 codes (any shape) -> float32 ``2^e * m`` (e: top 8 bits, m: low 24, signed)."""
    v = raw.astype(np.int32)
    e = v >> 24
    m = (v << 8) >> 8
    return np.ldexp(m.astype(np.float64), e).astype(np.float32)


def decode_buffer_view(ext: dict, data: bytes) -> bytes:
    """The decoded bytes (``count * byteStride``) of a bufferView's ``EXT_meshopt_compression``
    object ``ext`` whose compressed bytes are ``data``."""
    mode = ext.get("mode")
    count = int(ext["count"])
    stride = int(ext["byteStride"])
    filt = ext.get("filter", "NONE")
    if mode == "ATTRIBUTES":
        allowed = {"NONE": True, "OCTAHEDRAL": stride in (4, 8), "QUATERNION": stride == 8,
                   "EXPONENTIAL": stride % 4 == 0}
        if filt not in allowed:
            raise MeshoptError(f"meshopt: unknown filter {filt!r}")
        if not allowed[filt]:
            raise MeshoptError(f"meshopt {filt}: byteStride {stride} is not allowed for this filter")
        out = decode_vertex_buffer(data, count, stride)
        if filt == "OCTAHEDRAL":
            arr = np.frombuffer(out, np.int8 if stride == 4 else np.int16).reshape(count, 4)
            return filter_octahedral(arr).tobytes()
        if filt == "QUATERNION":
            return filter_quaternion(np.frombuffer(out, np.int16).reshape(count, 4)).tobytes()
        if filt == "EXPONENTIAL":
            return filter_exponential(np.frombuffer(out, np.int32)).tobytes()
        return out
    if filt not in ("NONE", None):
        raise MeshoptError(f"meshopt {mode}: filter {filt!r} is only allowed on ATTRIBUTES")
    if stride not in (2, 4):
        raise MeshoptError(f"meshopt {mode}: byteStride {stride}, expected 2 or 4")
    if mode == "TRIANGLES":
        idx = decode_index_buffer(data, count, stride)
    elif mode == "INDICES":
        idx = decode_index_sequence(data, count, stride)
    else:
        raise MeshoptError(f"meshopt: unknown mode {mode!r}")
    return idx.astype(np.uint16 if stride == 2 else np.uint32).tobytes()
