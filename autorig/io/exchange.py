"""Rig formats of other methods: RigNet's rig txt (read/write), Pinocchio's output (read).

RigNet ``rig_info`` txt, one record per line::

    joints NAME x y z
    root NAME
    hier PARENT CHILD
    skin VERTEX_INDEX NAME WEIGHT [NAME WEIGHT ...]

Pinocchio: ``skeleton.out`` has one joint per line, ``index x y z parent`` (parent -1
for the root); ``attachment.out`` has one row per vertex with one weight per bone,
bone ``k`` ending at joint ``k + 1``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autorig.errors import InputError
from autorig.io.atomic import atomic_write_text


@dataclass
class RigNetRig:
    """A RigNet rig.

    Attributes:
        names: (J,) joint names in file order. joints: (J, 3) positions.
        parents: (J,) int64, -1 for the root. root: the root's name.
        weights: (V, J) skin weights as stored (rows are not renormalised), or None
            when the file has no ``skin`` lines.
    """

    names: list[str]
    joints: np.ndarray
    parents: np.ndarray
    root: str
    weights: np.ndarray | None = None


def _read_lines(path: Path) -> list[str]:
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        return path.read_text(errors="replace").splitlines()
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None


def read_rignet_rig(path: str | Path, num_verts: int | None = None) -> RigNetRig:
    """Read a RigNet rig txt. ``num_verts`` sets the weight rows (default: largest index + 1)."""
    path = Path(path)
    names: list[str] = []
    pos: list[list[float]] = []
    root: str | None = None
    hier: list[tuple[str, str, int]] = []
    skin: list[tuple[int, list[tuple[str, float]], int]] = []
    for ln, line in enumerate(_read_lines(path), 1):
        t = line.split()
        if not t or t[0].startswith("#"):
            continue
        try:
            if t[0] == "joints":
                if len(t) != 5:
                    raise ValueError("expected 'joints NAME x y z'")
                if t[1] in names:
                    raise ValueError(f"joint {t[1]!r} defined twice")
                names.append(t[1])
                pos.append([float(x) for x in t[2:5]])
            elif t[0] == "root":
                if len(t) != 2:
                    raise ValueError("expected 'root NAME'")
                root = t[1]
            elif t[0] == "hier":
                if len(t) != 3:
                    raise ValueError("expected 'hier PARENT CHILD'")
                hier.append((t[1], t[2], ln))
            elif t[0] == "skin":
                if len(t) < 4 or len(t) % 2:
                    raise ValueError("expected 'skin VERTEX NAME WEIGHT [NAME WEIGHT ...]'")
                pairs = [(t[i], float(t[i + 1])) for i in range(2, len(t), 2)]
                skin.append((int(t[1]), pairs, ln))
            else:
                raise ValueError(f"unknown record {t[0]!r}")
        except ValueError as e:
            raise InputError(f"{path}:{ln}: malformed RigNet line ({e})") from None
    if not names:
        raise InputError(f"{path}: no 'joints' lines (not a RigNet rig)")
    index = {n: i for i, n in enumerate(names)}
    parents = np.full(len(names), -1, dtype=np.int64)
    for p, c, ln in hier:
        if p not in index or c not in index:
            raise InputError(f"{path}:{ln}: hier names an undefined joint ({p!r} -> {c!r})")
        if parents[index[c]] >= 0:
            raise InputError(f"{path}:{ln}: joint {c!r} has two parents")
        parents[index[c]] = index[p]
    if root is None:
        roots = [names[i] for i in np.flatnonzero(parents < 0)]
        if len(roots) != 1:
            raise InputError(f"{path}: no 'root' line and {len(roots)} parentless joints")
        root = roots[0]
    if root not in index:
        raise InputError(f"{path}: root {root!r} is not a defined joint")
    if parents[index[root]] >= 0:
        raise InputError(f"{path}: the root {root!r} has a parent")
    _check_acyclic(parents, path)
    weights = None
    if skin:
        nv = max(v for v, _, _ in skin) + 1
        if num_verts is not None:
            if nv > num_verts:
                raise InputError(f"{path}: skin line for vertex {nv - 1} but the mesh has {num_verts} vertices")
            nv = num_verts
        weights = np.zeros((nv, len(names)))
        for v, pairs, ln in skin:
            if v < 0:
                raise InputError(f"{path}:{ln}: negative vertex index")
            for n, w in pairs:
                if n not in index:
                    raise InputError(f"{path}:{ln}: skin names an undefined joint {n!r}")
                weights[v, index[n]] += w
    return RigNetRig(names, np.asarray(pos, dtype=np.float64), parents, root, weights)


def _check_acyclic(parents: np.ndarray, path) -> None:
    for j in range(len(parents)):
        seen, k = set(), j
        while k >= 0:
            if k in seen:
                raise InputError(f"{path}: the joint hierarchy has a cycle")
            seen.add(k)
            k = int(parents[k])


def write_rignet_rig(
    path: str | Path,
    joints: np.ndarray,
    weights: np.ndarray | None = None,
    names: list[str] | None = None,
    parents=None,
    threshold: float = 0.0,
    precision: int = 8,
) -> None:
    """Write a RigNet rig txt (atomically).

    Args:
        joints: (J, 3) positions. weights: (V, J) or None (no skin lines).
        names: joint names without whitespace (default: the 22 joint names).
        parents: (J,) with exactly one -1 (default: the 22-joint parents).
        threshold: skin entries with weight <= threshold are left out.
    """
    from autorig.skeleton import JOINT_NAMES, PARENTS

    joints = np.asarray(joints, dtype=np.float64)
    J = len(joints)
    names = list(names if names is not None else JOINT_NAMES)
    parents = [int(p) for p in (parents if parents is not None else PARENTS)]
    if joints.shape != (J, 3) or len(names) != J or len(parents) != J:
        raise InputError(f"write_rignet_rig: joints {joints.shape}, {len(names)} names, {len(parents)} parents disagree")
    if any(len(n.split()) != 1 for n in names):
        raise InputError("write_rignet_rig: joint names must be single words")
    roots = [j for j in range(J) if parents[j] < 0]
    if len(roots) != 1:
        raise InputError(f"write_rignet_rig: a RigNet rig has one root, got {len(roots)}")
    if not np.isfinite(joints).all():
        raise InputError("write_rignet_rig: joint positions must be finite")
    f = f"{{:.{precision}f}}"
    lines = [f"joints {n} " + " ".join(f.format(x) for x in p) for n, p in zip(names, joints)]
    lines.append(f"root {names[roots[0]]}")
    if weights is not None:
        W = np.asarray(weights, dtype=np.float64)
        if W.ndim != 2 or W.shape[1] != J:
            raise InputError(f"write_rignet_rig: weights must be (V, {J})")
        for v, row in enumerate(W):
            nz = np.flatnonzero(row > threshold)
            if len(nz):
                lines.append(f"skin {v} " + " ".join(f"{names[j]} {f.format(row[j])}" for j in nz))
    for c, p in enumerate(parents):
        if p >= 0:
            lines.append(f"hier {names[p]} {names[c]}")
    atomic_write_text(path, "\n".join(lines) + "\n")


@dataclass
class PinocchioRig:
    """Pinocchio output.

    Attributes:
        joints: (J, 3) positions, indexed as in skeleton.out. parents: (J,), -1 root.
        bone_weights: (V, J - 1) attachment rows (bone k ends at joint k + 1), or None.
    """

    joints: np.ndarray
    parents: np.ndarray
    bone_weights: np.ndarray | None = None

    def joint_weights(self) -> np.ndarray:
        """(V, J) per-joint weights: a bone's weight goes to the joint that rotates it
        (its parent end), the convention of :mod:`autorig.skeleton`; rows renormalised."""
        if self.bone_weights is None:
            raise InputError("no attachment weights were read")
        V, B = self.bone_weights.shape
        W = np.zeros((V, len(self.joints)))
        for k in range(B):
            W[:, self.parents[k + 1]] += self.bone_weights[:, k]
        s = W.sum(1, keepdims=True)
        return W / np.where(s > 0, s, 1.0)


def read_pinocchio(skeleton_path: str | Path, attachment_path: str | Path | None = None) -> PinocchioRig:
    """Read Pinocchio's ``skeleton.out`` and, optionally, ``attachment.out``."""
    sp = Path(skeleton_path)
    rows: dict[int, tuple[list[float], int]] = {}
    for ln, line in enumerate(_read_lines(sp), 1):
        t = line.split()
        if not t:
            continue
        try:
            if len(t) != 5:
                raise ValueError("expected 'index x y z parent'")
            i, p = int(t[0]), int(t[4])
            if i in rows:
                raise ValueError(f"joint {i} listed twice")
            rows[i] = ([float(x) for x in t[1:4]], p)
        except ValueError as e:
            raise InputError(f"{sp}:{ln}: malformed skeleton line ({e})") from None
    if not rows:
        raise InputError(f"{sp}: no joints")
    J = len(rows)
    if sorted(rows) != list(range(J)):
        raise InputError(f"{sp}: joint indices must be 0..{J - 1}")
    joints = np.array([rows[i][0] for i in range(J)])
    parents = np.array([rows[i][1] for i in range(J)], dtype=np.int64)
    if (parents >= J).any() or (parents < -1).any() or (parents < 0).sum() != 1:
        raise InputError(f"{sp}: parents must index joints, with exactly one root (-1)")
    _check_acyclic(parents, sp)
    bw = None
    if attachment_path is not None:
        ap = Path(attachment_path)
        vals = []
        for ln, line in enumerate(_read_lines(ap), 1):
            t = line.split()
            if not t:
                continue
            try:
                row = [float(x) for x in t]
            except ValueError:
                raise InputError(f"{ap}:{ln}: non-numeric weight") from None
            if len(row) != J - 1:
                raise InputError(f"{ap}:{ln}: {len(row)} weights, expected one per bone ({J - 1})")
            vals.append(row)
        if not vals:
            raise InputError(f"{ap}: no weight rows")
        bw = np.array(vals)
    return PinocchioRig(joints, parents, bw)


# ----------------------------------------------------------------------------------
# OBJ with its look (MTL + textures)
# ----------------------------------------------------------------------------------

_IMAGE_EXT = {"image/png": ".png", "image/jpeg": ".jpg", "image/webp": ".webp", "image/bmp": ".bmp",
              "image/tiff": ".tif", "image/x-tga": ".tga", "image/vnd-ms.dds": ".dds"}


def _safe_name(s: str, fallback: str) -> str:
    import re

    s = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(s or "")).strip("._")
    return s or fallback


def write_obj_with_look(path: str | Path, verts: np.ndarray, faces: np.ndarray, look, comment: str = "") -> list[Path]:
    """OBJ + MTL + texture files: the mesh's ``v`` lines as the plain OBJ has them, each
    primitive's first UV set as ``vt`` (OBJ holds one), ``usemtl`` per primitive, and
    ``PATH.mtl`` with the materials (Kd, d, Ke, PBR ``Pm``/``Pr``, ``map_Kd``, ``norm``,
    ``map_Ke``), the images written as they came into ``textures/`` beside it.

    Args:
        verts: (V, 3) positions. faces: (F, 3) (used when ``look`` has no primitives).
        look: :class:`autorig.io.materials.Look` over ``verts``.
    Returns:
        the files written besides ``path`` (MTL, textures).
    """
    path = Path(path)
    v = np.asarray(verts, dtype=np.float64)
    look.check(len(v))
    mtl = path.with_suffix(".mtl")
    tex_dir = path.parent / "textures"
    written = [mtl]
    image_files: dict[int, str] = {}
    taken: set[str] = set()
    for i, img in enumerate(look.images):
        stem = _safe_name(img.name, f"image{i}")
        name = stem + _IMAGE_EXT.get(img.mime, ".bin")
        k = 1
        while name in taken:
            name = f"{stem}_{k}{_IMAGE_EXT.get(img.mime, '.bin')}"
            k += 1
        taken.add(name)
        tex_dir.mkdir(exist_ok=True)
        (tex_dir / name).write_bytes(img.data)
        written.append(tex_dir / name)
        image_files[i] = f"textures/{name}"
    mat_names: list[str] = []
    for i, m in enumerate(look.materials):
        n = _safe_name(m.name, f"material{i}")
        while n in mat_names:
            n += f"_{i}"
        mat_names.append(n)

    def tex_file(ref) -> str | None:
        if ref is None or not 0 <= ref.index < len(look.textures):
            return None
        return image_files.get(look.textures[ref.index].image)

    lines = []
    need_default = False
    for i, m in enumerate(look.materials):
        c = m.base_color_factor
        lines += [f"newmtl {mat_names[i]}", f"Kd {c[0]:.6g} {c[1]:.6g} {c[2]:.6g}", f"d {c[3]:.6g}",
                  f"Ke {m.emissive_factor[0]:.6g} {m.emissive_factor[1]:.6g} {m.emissive_factor[2]:.6g}",
                  f"Pm {m.metallic_factor:.6g}", f"Pr {m.roughness_factor:.6g}", "illum 2"]
        for key, ref in (("map_Kd", m.base_color_texture), ("norm", m.normal_texture),
                         ("map_Ke", m.emissive_texture)):
            f = tex_file(ref)
            if f:
                lines.append(f"{key} {f}")
        lines.append("")
    body = []
    vt_off = 1
    for p in look.primitives:
        body.append(f"o {_safe_name(p.mesh_name, 'part')}")
        if p.material is not None:
            body.append(f"usemtl {mat_names[p.material]}")
        else:
            need_default = True
            body.append("usemtl default")
        vi = p.verts_index[p.faces] + 1
        if 0 in p.uvs:
            uv = np.asarray(p.uvs[0], dtype=np.float64)
            body.append("\n".join(f"vt {a:.7g} {1.0 - b:.7g}" for a, b in uv))
            ti = p.faces + vt_off
            vt_off += len(uv)
            body.append("\n".join(f"f {a}/{d} {b}/{e} {c}/{f}" for (a, b, c), (d, e, f) in zip(vi, ti)))
        else:
            body.append("\n".join(f"f {a} {b} {c}" for a, b, c in vi))
    if need_default:
        lines += ["newmtl default", "Kd 0.8 0.8 0.8", "d 1", "Pm 0", "Pr 0.9", "illum 2", ""]
    mtl.write_text("# autorig materials\n" + "\n".join(lines))
    with open(path, "w") as fh:
        if comment:
            fh.write(f"# {comment}\n")
        fh.write(f"mtllib {mtl.name}\n")
        np.savetxt(fh, v, fmt="v %.9g %.9g %.9g")
        fh.write("\n".join(body) + "\n")
    return written
