#!/usr/bin/env python
"""Decode time of meshopt-compressed GLBs against the same files uncompressed.

    python scripts/benchmark_gltf_decode.py [--files GLOB] [--repeat N]

For each file (default: ``../shared/data/characters/valid_avatars/*.glb``) it writes,
in a temporary folder, the same document with every EXT_meshopt_compression view
replaced by its decoded bytes (the baseline: what reading costs without the codec),
then times, alternating the two, best of ``--repeat``:

* ``decode``: opening the document and reading every buffer view (for the compressed
  file, the meshopt decoder's own time);
* ``load_rigged``: the rigged-character reader (``autorig.io.character.load_rigged``,
  no animation), as the training data's builder calls it.

The cache of decoded views (``autorig.io.gltf_doc``) is cleared before every timed call.

Prints one line per file and the totals with the compressed / plain ratio.
"""
from __future__ import annotations

import argparse
import glob
import json
import platform
import struct
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def plain_copy(src: Path, dst: Path) -> None:
    """``src`` with its meshopt views stored decoded in one new GLB buffer."""
    from autorig.io.gltf_doc import GltfDocument

    d = GltfDocument(src)
    j = json.loads(json.dumps(d.j))
    blob = bytearray()
    for i, v in enumerate(j.get("bufferViews", [])):
        data = d.buffer_view(i)
        blob += b"\0" * (-len(blob) % 4)
        v.pop("extensions", None)
        v.update({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
        blob += data
    j["buffers"] = [{"byteLength": len(blob)}]
    for key in ("extensionsUsed", "extensionsRequired"):
        if key in j:
            j[key] = [e for e in j[key] if e != "EXT_meshopt_compression"]
    js = json.dumps(j).encode()
    js += b" " * (-len(js) % 4)
    blob += b"\0" * (-len(blob) % 4)
    dst.write_bytes(struct.pack("<4sII", b"glTF", 2, 28 + len(js) + len(blob)) + struct.pack("<I4s", len(js), b"JSON")
                    + js + struct.pack("<I4s", len(blob), b"BIN\0") + bytes(blob))


def decode_all(path: Path) -> int:
    from autorig.io.gltf_doc import GltfDocument

    d = GltfDocument(path)
    return sum(len(d.buffer_view(i)) for i in range(len(d.j.get("bufferViews", []))))


def load(path: Path) -> int:
    from autorig.io.character import load_rigged

    return len(load_rigged(path, anim=False).rest_verts)


def best(fn, path: Path, repeat: int) -> float:
    from autorig.io import gltf_doc

    ts = []
    for _ in range(repeat):
        gltf_doc._DECODED.clear()  # time the decoder, not the cache of decoded views
        t0 = time.perf_counter()
        fn(path)
        ts.append(time.perf_counter() - t0)
    return min(ts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--files", default=str(ROOT.parent / "shared" / "data" / "characters" / "valid_avatars" / "*.glb"))
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    files = sorted(Path(p) for p in glob.glob(args.files))
    if not files:
        print(f"no files match {args.files}", file=sys.stderr)
        return 1
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}; "
          f"{len(files)} files, best of {args.repeat}")
    tot = {"decode": [0.0, 0.0], "load_rigged": [0.0, 0.0]}
    with tempfile.TemporaryDirectory() as tmp:
        for f in files:
            plain = Path(tmp) / f.name
            plain_copy(f, plain)
            nbytes = decode_all(f)
            row = []
            for name, fn in (("decode", decode_all), ("load_rigged", load)):
                tc = best(fn, f, args.repeat)
                tp = best(fn, plain, args.repeat)
                tot[name][0] += tc
                tot[name][1] += tp
                row.append(f"{name} {tc:.2f} s vs plain {tp:.2f} s")
            print(f"{f.name}: {f.stat().st_size / 1e6:.1f} MB -> {nbytes / 1e6:.1f} MB of views; " + "; ".join(row))
            plain.unlink()
    for name, (tc, tp) in tot.items():
        print(f"total {name}: compressed {tc:.1f} s, plain {tp:.1f} s, ratio {tc / tp:.2f}x "
              f"(mean {tc / len(files):.2f} s per file)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
