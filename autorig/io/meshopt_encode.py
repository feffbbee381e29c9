"""Encoder for glTF's ``EXT_meshopt_compression`` buffer views (lossless), the inverse of
:mod:`autorig.io.meshopt_decode`, written from the same specification (Appendix A).

Used by ``autorig rig --compress meshopt``. Only the two codecs a rig needs are written:

* ``ATTRIBUTES`` (codec version 0) for vertex attributes, inverse bind matrices and
  animation samplers: per block of up to 256 elements, per byte column, the zigzagged
  byte deltas of each group of 16 are stored in the smallest of the four group modes
  (all zero, 2-bit, 4-bit with explicit outliers, raw bytes). Vectorised with numpy.
* ``TRIANGLES`` (index codec version 1) for triangle lists: each triangle is coded
  against a 16-entry edge FIFO and vertex FIFO (the decoder's state, mirrored here), so a
  triangle sharing an edge with a recent one usually costs one byte. Sequential by design.

No quantization and no filter is applied: the decoded bytes are exactly the input bytes.
"""
from __future__ import annotations

import numpy as np

_VERTEX_HEADER = 0xA0
_TRIANGLE_HEADER = 0xE1
#: (z, w) pairs of the fresh-triangle codes 0xf0 .. 0xfd: vertex ``a`` is the next new
#: vertex, ``b`` and ``c`` are new (0) or among the last three vertex FIFO entries (1-3).
_CODEAUX = bytes([0x00, 0x10, 0x01, 0x20, 0x02, 0x30, 0x03, 0x12, 0x21, 0x13, 0x31, 0x23, 0x32, 0x11, 0, 0])
_CODEAUX_INDEX = {zw: i for i, zw in enumerate(_CODEAUX[:14])}


def _zigzag8(d: np.ndarray) -> np.ndarray:
    """uint8 two's-complement deltas -> uint8 zigzag codes."""
    s = d.view(np.int8).astype(np.int16)
    return (((s << 1) ^ (s >> 7)) & 0xFF).astype(np.uint8)


def encode_vertex_buffer(data: np.ndarray) -> bytes:
    """Mode ``ATTRIBUTES``: ``data`` (count, stride) uint8, stride a multiple of 4 up to 256.

    The first element is the baseline (stored in the tail), so its deltas are zero.
    """
    data = np.ascontiguousarray(data, dtype=np.uint8)
    count, stride = data.shape
    if stride <= 0 or stride > 256 or stride % 4:
        raise ValueError(f"meshopt ATTRIBUTES: stride {stride} is not a multiple of 4 up to 256")
    out = [bytes([_VERTEX_HEADER])]
    baseline = data[0] if count else np.zeros(stride, np.uint8)
    max_block = min((8192 // stride) & ~15, 256)
    prev = baseline
    for start in range(0, count, max_block):
        blk = data[start: start + max_block]
        n = len(blk)
        groups = (n + 15) // 16
        deltas = blk - np.vstack([prev[None], blk[:-1]])  # uint8 arithmetic wraps, as the codec's does
        z = np.zeros((groups * 16, stride), np.uint8)
        z[:n] = _zigzag8(deltas)
        zg = z.T.reshape(stride, groups, 16)  # (column, group, lane)
        over3, over15 = (zg >= 3).sum(-1), (zg >= 15).sum(-1)
        size = np.stack([np.where(zg.any(-1), 1 << 30, 0), 4 + over3, 8 + over15, np.full_like(over3, 16)])
        mode = size.argmin(0)  # (column, group); ties take the lower mode
        # Each group as 32 byte slots: packed codes or raw bytes (A), then explicit outliers (B).
        a = np.zeros((stride, groups, 16), np.uint8)
        a_valid = np.zeros((stride, groups, 16), bool)
        for m, bits in ((1, 2), (2, 4)):
            per = 8 // bits
            codes = np.minimum(zg, (1 << bits) - 1).reshape(stride, groups, 16 // per, per).astype(np.uint16)
            shifts = (8 - bits) - bits * np.arange(per)  # the first code in the high bits
            packed = (codes << shifts).sum(-1).astype(np.uint8)  # (column, group, 16 / per)
            sel = mode == m
            a[sel, : 16 // per] = packed[sel]
            a_valid[sel, : 16 // per] = True
        sel = mode == 3
        a[sel] = zg[sel]
        a_valid[sel] = True
        b_valid = ((mode == 1)[..., None] & (zg >= 3)) | ((mode == 2)[..., None] & (zg >= 15))
        slots = np.concatenate([a, zg], axis=-1).reshape(stride, groups * 32)
        valid = np.concatenate([a_valid, b_valid], axis=-1).reshape(stride, groups * 32)
        hbytes = (groups + 3) // 4
        mpad = np.zeros((stride, hbytes * 4), np.uint8)
        mpad[:, :groups] = mode
        header = (mpad.reshape(stride, hbytes, 4) << (2 * np.arange(4))).sum(-1).astype(np.uint8)
        # Per column: its header, then its groups in order.
        allb = np.concatenate([header, slots], axis=1)
        allv = np.concatenate([np.ones_like(header, bool), valid], axis=1)
        out.append(allb[allv].tobytes())
        prev = blk[-1]
    out.append(bytes(max(0, 32 - stride)) + baseline.tobytes())
    return b"".join(out)


def _leb128(v: int) -> bytes:
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _zigzag32(d: int) -> int:
    d = ((d + 0x80000000) & 0xFFFFFFFF) - 0x80000000  # as a signed 32-bit value
    return ((d << 1) ^ (d >> 31)) & 0xFFFFFFFF


def encode_index_buffer(indices: np.ndarray) -> bytes:
    """Mode ``TRIANGLES``: ``indices`` (3F,) of a triangle list -> the compressed stream.

    Triangles are kept in order; a triangle may be rotated (``(a, b, c)`` as ``(b, c, a)``),
    which keeps its winding.
    """
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    if len(idx) % 3:
        raise ValueError(f"meshopt TRIANGLES: {len(idx)} indices are not a whole number of triangles")
    tris = idx.reshape(-1, 3).tolist()
    codes = bytearray()
    data = bytearray()
    ef_a, ef_b = [-1] * 16, [-1] * 16
    vf = [-1] * 16
    eo = vo = 0
    nxt = last = 0

    def push_v(v):
        nonlocal vo
        vf[vo] = v
        vo = (vo + 1) & 15

    def push_e(x, y):
        nonlocal eo
        ef_a[eo], ef_b[eo] = x, y
        eo = (eo + 1) & 15

    def explicit(v):
        nonlocal last
        data.extend(_leb128(_zigzag32(v - last)))
        last = v

    for t in tris:
        rots = ((t[0], t[1], t[2]), (t[1], t[2], t[0]), (t[2], t[0], t[1]))
        hit = None
        for hi in range(15):
            e = (eo - 1 - hi) & 15
            pair = (ef_a[e], ef_b[e])
            for a, b, c in rots:
                if pair == (a, b):
                    hit = (hi, a, b, c)
                    break
            if hit:
                break
        if hit:
            hi, a, b, c = hit
            if c == nxt:
                lo = 0
                nxt += 1
                push_v(c)
            else:
                lo = next((k for k in range(1, 13) if vf[(vo - 1 - k) & 15] == c), None)
                if lo is None:
                    if c == last - 1:
                        lo = 13
                        last = c
                    elif c == last + 1:
                        lo = 14
                        last = c
                    else:
                        lo = 15
                        explicit(c)
                    push_v(c)
            codes.append((hi << 4) | lo)
            push_e(c, b)
            push_e(a, c)
            continue
        # No shared edge: a fresh triangle, rotated so that a new vertex comes first if one does.
        a, b, c = next((r for r in rots if r[0] == nxt), rots[0])
        a_next = a == nxt
        n2 = nxt + 1 if a_next else nxt

        def ref(v, n):
            if v == n:
                return 0
            k = next((k for k in range(1, 15) if vf[(vo - k) & 15] == v), None)
            return 15 if k is None else k

        z = ref(b, n2)
        w = ref(c, n2 + 1 if z == 0 else n2)
        zw = (z << 4) | w
        if a_next and zw in _CODEAUX_INDEX:
            codes.append(0xF0 | _CODEAUX_INDEX[zw])
        else:
            if zw == 0:  # a 0 byte after 0xfe/0xff restarts the new-vertex counter: code w explicitly
                w, zw = 15, 0x0F
            codes.append(0xFE if a_next else 0xFF)
            data.append(zw)
            if not a_next:
                explicit(a)
        if a_next:
            nxt += 1
        for v, sel in ((b, z), (c, w)):
            if sel == 0:
                nxt += 1
            elif sel == 15:
                explicit(v)
        push_e(b, a)
        push_e(c, b)
        push_e(a, c)
        push_v(a)
        if z in (0, 15):
            push_v(b)
        if w in (0, 15):
            push_v(c)
    return bytes([_TRIANGLE_HEADER]) + bytes(codes) + bytes(data) + _CODEAUX
