"""Helpers for the pipeline / CLI tests: tiny trained weights, an oracle model, meshes.

Until shipped weights exist, the end-to-end tests need *some* trained checkpoints.
:func:`tiny_weights` trains the three real networks (autorig.models, their own loss
functions, saved with autorig.train.checkpoint so ``load_model`` reads them) for a
few hundred steps on procedural humanoids, at a 32^3 grid, in well under a minute.
The result is cached on disk keyed by the hash of the sources it depends on, so one
test session (and the CLI subprocesses it starts) trains at most once.

:class:`OracleModels` answers with the ground truth of a procedural character: it
lets tests check the pipeline's frames, bind skeleton and export chain exactly,
independent of network accuracy.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np

from autorig.skeleton import NUM_JOINTS, PARENTS

REPO = Path(__file__).resolve().parents[1]
TINY_RESOLUTION = 32
# The cache stays valid while these are unchanged: they decide whether a checkpoint
# loads and what its networks compute (the training data's generator does not).
_SOURCES = ["tests/_rig_helpers.py", "autorig/models/jointnet.py", "autorig/models/rotnet.py",
            "autorig/models/skinnet.py", "autorig/models/__init__.py", "autorig/train/checkpoint.py"]

_CHAR_CACHE: dict = {}


def humanoid(pose="walk", n=3000, yaw=0.0, height=1.75, seed=0):
    """A cached procedural humanoid (see autorig.commands.demo.procedural_humanoid)."""
    from autorig.commands.demo import procedural_humanoid

    key = (str(pose), n, yaw, height, seed)
    if key not in _CHAR_CACHE:
        _CHAR_CACHE[key] = procedural_humanoid(pose, target_vertices=n, yaw_degrees=yaw, height=height, seed=seed)
    return _CHAR_CACHE[key]


def _source_hash() -> str:
    h = hashlib.sha256()
    for rel in _SOURCES:
        p = REPO / rel
        h.update(rel.encode())
        h.update(p.read_bytes() if p.exists() else b"-")
    return h.hexdigest()[:16]


def tiny_weights() -> Path:
    """A folder with tiny trained jointnet.pt, rotnet.pt and skinnet.pt (cached)."""
    root = Path(os.environ.get("AUTORIG_TEST_CACHE", Path(tempfile.gettempdir()) / "autorig-test-cache"))
    out = root / f"tiny-weights-{_source_hash()}"
    if all((out / n).is_file() for n in ("jointnet.pt", "rotnet.pt", "skinnet.pt")):
        return out
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".tiny-", dir=root))
    train_tiny_weights(tmp)
    try:
        os.replace(tmp, out)
    except OSError:  # another process won the race; its result is as good
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
    return out


def _training_samples(n_poses: int, n_verts: int, seed: int):
    """Posed procedural humanoids in the network frame with SDFs and GT."""
    from autorig.geometry.normalize import fit_normalization
    from autorig.geometry.voxel import compute_sdf

    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_poses):
        c = humanoid("random", n=n_verts, yaw=float(rng.uniform(0, 360)), height=float(rng.uniform(1.4, 1.9)),
                     seed=seed * 1000 + i)
        norm = fit_normalization(c.verts, "Y")
        v, j = norm.apply(c.verts), norm.apply(c.joints)
        sdf = compute_sdf(v, c.faces, resolution=TINY_RESOLUTION)
        out.append(dict(verts=v, faces=c.faces, joints=j, rot=c.global_rot, weights=c.weights, sdf=sdf))
    return out


def train_tiny_weights(folder: Path, seed: int = 0) -> None:
    import torch

    torch.manual_seed(seed)
    # One thread: these tensors are tiny, and on a busy 2-core machine torch's thread
    # pool spends most of its time synchronising (measured 18x slower with 2 threads).
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _train(folder, seed)
    finally:
        torch.set_num_threads(threads)


def _train(folder: Path, seed: int) -> None:
    import torch

    from autorig.commands.demo import pose_rotations, procedural_bind_joints, random_pose
    from autorig.geometry.geodesic import bone_distances
    from autorig.geometry.kinematics import bind_joints_from_pose, forward_kinematics
    from autorig.geometry.rotations import axis_rotation
    from autorig.models.jointnet import JointNet, heatmap_spec, jointnet_loss, sdf_to_input
    from autorig.models.rotnet import RotNet, rotnet_loss
    from autorig.models.skinnet import SkinNet, collate_graphs, soft_cross_entropy
    from autorig.models.skinnet import skinnet_item
    from autorig.train.checkpoint import make_state, save_checkpoint

    samples = _training_samples(12, 1500, seed)

    # --- JointNet
    jn = JointNet(resolution=TINY_RESOLUTION, channels=8, stacks=1, depth=2, blocks=1, norm="group", sigma=2.0)
    x = torch.stack([torch.from_numpy(sdf_to_input(s["sdf"].values, s["sdf"].spec.voxel_size))[None] for s in samples])
    hm = torch.stack([torch.as_tensor(np.asarray(heatmap_spec(s["sdf"].spec.origin, s["sdf"].spec.voxel_size,
                                                              TINY_RESOLUTION).world_to_grid(s["joints"])),
                                      dtype=torch.float32) for s in samples])
    opt = torch.optim.Adam(jn.parameters(), lr=3e-3)
    jn.train()
    for step in range(60):
        idx = torch.randint(0, len(samples), (4,))
        loss = jointnet_loss(jn(x[idx]), hm[idx], jn.sigma_heatmap, pos_weight=20.0).total
        opt.zero_grad()
        loss.backward()
        opt.step()
    save_checkpoint(folder / "jointnet.pt", make_state(net="jointnet", model=jn, step=60, epoch=0,
                                                       config={"net": "jointnet", "model": dict(jn.hparams)}))

    # --- RotNet: joints and rotations from random poses need no meshes.
    rng = np.random.default_rng(seed)
    bind = procedural_bind_joints()
    offsets = np.array([bind[j] - (bind[PARENTS[j]] if PARENTS[j] >= 0 else 0.0) for j in range(NUM_JOINTS)])
    locs = []
    for i in range(1024):
        L = pose_rotations(random_pose(rng))
        L[0] = axis_rotation("Y", np.asarray(rng.uniform(0, 2 * np.pi))) @ L[0]
        locs.append(L)
    G, P = forward_kinematics(np.stack(locs), np.broadcast_to(offsets, (1024, NUM_JOINTS, 3)).copy(),
                              list(PARENTS), np.broadcast_to(bind[0], (1024, 3)).copy())
    P = (P - P[:, :1]) / 1.75  # network-frame-like scale
    gt_bind = bind_joints_from_pose(P, G, list(PARENTS))
    Pt, Gt, Bt = (torch.as_tensor(a, dtype=torch.float32) for a in (P, G, gt_bind))
    rn = RotNet(hidden=64, layers=2, dropout=0.0)
    opt = torch.optim.Adam(rn.parameters(), lr=3e-3)
    rn.train()
    for step in range(300):
        idx = torch.randint(0, len(Pt), (128,))
        pred = rn(Pt[idx])
        loss = rotnet_loss(pred, Gt[idx], Pt[idx], Bt[idx], torch.ones(128)).total
        opt.zero_grad()
        loss.backward()
        opt.step()
    save_checkpoint(folder / "rotnet.pt", make_state(net="rotnet", model=rn, step=300, epoch=0,
                                                     config={"net": "rotnet", "model": dict(rn.hparams)}))

    # --- SkinNet on GT-joint geodesic features and the proxy weights.
    sn = SkinNet(channels=16, layers=2, global_channels=32, head=(32,), knn=6, tau=0.02)
    items = []
    for s in samples[:6]:
        bd = bone_distances(s["verts"], s["sdf"], s["joints"])
        item = skinnet_item(s["verts"], s["faces"], bd, s["joints"], knn=6, tau=0.02)
        item["v_weights"] = s["weights"].astype(np.float32)
        items.append(item)
    opt = torch.optim.Adam(sn.parameters(), lr=3e-3)
    sn.train()
    for step in range(80):
        batch = collate_graphs([items[int(i)] for i in np.random.default_rng(step).choice(len(items), 2, False)])
        g = batch["graph"]
        loss = soft_cross_entropy(sn(g), batch["v_weights"], g.batch, g.num_graphs)
        opt.zero_grad()
        loss.backward()
        opt.step()
    save_checkpoint(folder / "skinnet.pt", make_state(net="skinnet", model=sn, step=80, epoch=0,
                                                      config={"net": "skinnet", "model": dict(sn.hparams)}))


class OracleModels:
    """Stands in for the networks with a procedural character's exact answers.

    The pipeline normalises the mesh it is given with fit_normalization; the oracle
    applies the same normalisation to the ground truth, so its joints land in the
    pipeline's network frame. Weights come from nearest ground-truth vertices.
    """

    resolution = 64  # the SDF feeds only the geodesics and warnings here; 32^3 loses the hands
    source = "oracle"

    def __init__(self, char, file_verts=None, up_axis="Y"):
        from autorig.geometry.normalize import fit_normalization

        self.char = char
        fv = char.verts if file_verts is None else file_verts
        self.norm = fit_normalization(fv, up_axis)
        self.R_up = self.norm.rotation
        # the oracle's truth lives in the Y-up output frame; express it in the network frame
        self.joints_net = (char.joints - self.norm.offset) * self.norm.scale
        self.verts_net = (char.verts - self.norm.offset) * self.norm.scale

    def predict_joints(self, sdf):
        return self.joints_net.copy(), np.ones(NUM_JOINTS)

    def predict_rotations(self, joints, **_):
        return np.asarray(self.char.global_rot, dtype=np.float64)

    def predict_weights(self, verts, faces, bone_dist, joints):
        from scipy.spatial import cKDTree

        _, idx = cKDTree(self.verts_net).query(np.asarray(verts))
        return np.asarray(self.char.weights, dtype=np.float64)[idx]


# ---------------------------------------------------------------------------------- files

def write_obj(path: Path, verts, faces=None, quads=None) -> Path:
    with open(path, "w") as fh:
        for v in np.asarray(verts, dtype=np.float64):
            fh.write("v %.9g %.9g %.9g\n" % tuple(v))
        if faces is not None:
            for f in np.asarray(faces, dtype=np.int64) + 1:
                fh.write("f %d %d %d\n" % tuple(f))
        if quads is not None:
            for f in np.asarray(quads, dtype=np.int64) + 1:
                fh.write("f %d %d %d %d\n" % tuple(f))
    return path


def pair_into_quads(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Greedily merge triangle pairs sharing an edge into quads (orientation kept).

    Returns (quads (Q, 4), leftover triangles (T, 3)).
    """
    f = np.asarray(faces, dtype=np.int64)
    owner: dict[tuple[int, int], int] = {}
    for t, tri in enumerate(f):
        for k in range(3):
            owner[(int(tri[k]), int(tri[(k + 1) % 3]))] = t
    used = np.zeros(len(f), bool)
    quads = []
    for t, tri in enumerate(f):
        if used[t]:
            continue
        for k in range(3):
            a, b, c = int(tri[k]), int(tri[(k + 1) % 3]), int(tri[(k + 2) % 3])
            # edge (b, c) of this triangle is (c, b) in its neighbour
            u = owner.get((c, b))
            if u is not None and not used[u] and u != t:
                d = next(int(x) for x in f[u] if x not in (b, c))
                quads.append((a, b, d, c))
                used[t] = used[u] = True
                break
    return np.asarray(quads, dtype=np.int64).reshape(-1, 4), f[~used]
