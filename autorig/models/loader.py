"""The pipeline's networks: JointNet, RotNet, SkinNet and the optional FacingNet and RefineNet behind
one small interface (:class:`Models`), loaded from a checkpoint folder or the shipped weights.

Each ``predict_*`` method applies the pre- and post-processing its network was trained with
(:mod:`autorig.models`), so :class:`autorig.pipeline.Pipeline` sees arrays in and arrays out.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from autorig.errors import InputError, short_line

CHECKPOINT_NAMES = {"jointnet": "jointnet.pt", "rotnet": "rotnet.pt", "skinnet": "skinnet.pt"}
#: loaded when the folder has it: FacingNet, whose facing turns a labelled-sides JointNet's grid
#: (required then) or names the sides in the skeleton decoder; RefineNet, which moves each decoded joint
#: by an offset read off the SDF around it; FrontNet, which tells whether a labelled-sides reading
#: saw the body from behind (FacingNet wrong by a half turn) and then reads it at the half turn
OPTIONAL_CHECKPOINT_NAMES = {"facingnet": "facingnet.pt", "refinenet": "refinenet.pt", "frontnet": "frontnet.pt"}


class Models:
    """JointNet, RotNet and SkinNet in eval mode, with the pre- and post-processing
    each was trained with (:mod:`autorig.models`).

    Build with :meth:`load` from a checkpoint folder, or directly from modules.
    """

    def __init__(self, jointnet, rotnet, skinnet, device: str = "cpu", source: str = "", facingnet=None,
                 refinenet=None, frontnet=None):
        self.jointnet, self.rotnet, self.skinnet, self.facingnet = jointnet, rotnet, skinnet, facingnet
        self.refinenet, self.frontnet = refinenet, frontnet
        self.device = device
        self.source = source
        for m in (jointnet, rotnet, skinnet, facingnet, refinenet, frontnet):
            if m is not None:
                m.eval()

    @property
    def resolution(self) -> int:
        return int(self.jointnet.hparams["resolution"])

    @classmethod
    def load(cls, weights, device: str = "cpu") -> "Models":
        import torch

        from autorig.models import load_model

        try:
            torch.device(device)
        except (RuntimeError, TypeError) as e:
            raise InputError(f"unknown torch device {device!r}: {short_line(e)}") from None
        if str(device).startswith("cuda") and not torch.cuda.is_available():
            raise InputError(f"device {device!r} requested but CUDA is not available here")
        if weights is None:
            weights, source = _default_weights()
        else:
            source = str(weights)
        if all(hasattr(weights, n) for n in CHECKPOINT_NAMES):  # already-built networks
            return cls(weights.jointnet, weights.rotnet, weights.skinnet, device, source,
                       getattr(weights, "facingnet", None), getattr(weights, "refinenet", None),
                       getattr(weights, "frontnet", None))
        if isinstance(weights, dict):
            states = weights
        else:
            folder = Path(weights)
            if not folder.is_dir():
                raise InputError(f"--weights {folder}: not a folder (expected jointnet.pt, rotnet.pt, skinnet.pt)")
            missing = [n for n in CHECKPOINT_NAMES.values() if not (folder / n).is_file()]
            if missing:
                raise InputError(f"--weights {folder}: missing {', '.join(missing)}")
            states = {k: folder / n for k, n in CHECKPOINT_NAMES.items()}
            states.update({k: folder / n for k, n in OPTIONAL_CHECKPOINT_NAMES.items() if (folder / n).is_file()})
        nets = {}
        for net in [*CHECKPOINT_NAMES, *(k for k in OPTIONAL_CHECKPOINT_NAMES if k in states)]:
            try:
                nets[net] = load_model(states[net], net, map_location=device)
            except InputError:
                raise
            except (OSError, RuntimeError, KeyError, ValueError, EOFError) as e:
                raise InputError(f"cannot load the {net} checkpoint {states[net]}: {short_line(e)}") from None
        return cls(nets["jointnet"], nets["rotnet"], nets["skinnet"], device, source, nets.get("facingnet"),
                   nets.get("refinenet"), nets.get("frontnet"))

    def predict_joints(self, sdf, pool=None, views: bool = False):
        """SDFGrid -> posed joints (22, 3) in its frame, and the peak heatmap probability (22,).

        ``pool``: an executor that runs the mirrored half of the test-time views (same result).
        ``views``: also return a :class:`ViewReadout` (each test-time view's peaks, and decodes
        of other views for the self-check's second try: the eight grid symmetries of an unlabelled
        network, the plain and mirrored views of a labelled-sides one), or None for a network read
        in one plain pass."""
        pos, conf, (_, vals, origin, vs, R, dec, facing, readout) = self._joints_and_heatmaps(sdf, pool)
        if not views:
            return pos, conf
        return pos, conf, readout

    def predict_joints_given(self, sdf, given: np.ndarray, pool=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`predict_joints` with joints fixed by hand: ``given`` (22, 3) in the SDF's
        frame, NaN rows for the others. Returns (joints, confidence, the automatic joints)."""
        from autorig.models.given_decode import decode_with_given, labelled_with_given

        auto, conf, (logits, vals, origin, vs, R, dec, _, _) = self._joints_and_heatmaps(sdf, pool)
        if dec.get("canonical"):
            pos = labelled_with_given(auto, given)
        else:
            pos = decode_with_given(logits, vals, origin, vs, R, dec, auto, given)
        return pos, conf, auto

    def _joints_and_heatmaps(self, sdf, pool=None):
        """(joints (22, 3), confidence (22,), (logits, SDF tensor, origin, voxel size, R, decode config,
        facing, a :class:`ViewReadout` of the views the logits average, or None for a single plain pass))."""
        import torch

        from autorig.models.joint_decode import decode_joints
        from autorig.models.jointnet import read_canonical, read_logits, sdf_to_input, tta_combine, tta_halves

        hp = self.jointnet.hparams
        vs = float(sdf.spec.voxel_size)
        R = int(sdf.spec.resolution)
        if R != int(hp["resolution"]):
            raise InputError(f"the SDF grid is {R}^3 but this JointNet was trained at {hp['resolution']}^3")
        vals = torch.as_tensor(np.asarray(sdf.values, dtype=np.float32), device=self.device)[None]
        x = sdf_to_input(vals, torch.tensor([vs]), float(hp.get("clip_voxels", 8.0)))[:, None]
        dec = getattr(self.jointnet, "decode", None) or {}   # how this network's heatmaps are read
        facing = halves = views = None
        with torch.inference_mode():
            if dec.get("canonical"):
                # labelled sides: read in the quarter turn that faces the body +Z (FacingNet's facing)
                facing = self.predict_facing(vals, vs)
                if facing is None:
                    raise InputError("this JointNet reads the body turned to face +Z and needs facingnet.pt "
                                     "beside jointnet.pt")
                logits, views = read_canonical(self.jointnet, x, dec, facing)
            elif dec.get("tta"):
                halves = tta_halves(self.jointnet, x, pool)
                logits = tta_combine(*halves)
            else:
                logits = read_logits(self.jointnet, x, dec)
            if facing is None and (dec.get("w_facenet") or dec.get("w_side")):
                facing = self.predict_facing(vals, vs)
        origin = np.asarray(sdf.spec.origin, dtype=np.float64)
        pos = decode_joints(logits, vals, origin[None], np.array([vs]), R, dec, facing=facing)[0]
        if dec.get("canonical") and self.frontnet is not None:
            pos, logits, views, facing = self._front_or_back(x, vals, origin, vs, R, dec, facing, pos, logits, views)
        with torch.inference_mode():
            conf = torch.sigmoid(logits.float().flatten(2).max(-1).values)[0]
        refine = None
        if self.refinenet is not None:
            from autorig.models.refinenet import refine_joints

            def refine(p: np.ndarray) -> np.ndarray:
                return refine_joints(self.refinenet, vals, origin[None], np.array([vs]), p[None])[0]

            pos = refine(pos)
        readout = None
        if views is not None:
            readout = ViewReadout.of_canonical(self.jointnet, x, views, vals, origin[None], vs, R, dec, facing,
                                               refine=refine)
        elif halves is not None:
            readout = ViewReadout.of_tta(halves, vals, origin[None], vs, R, dec, facing, refine=refine)
        return pos, conf.cpu().numpy(), (logits, vals, origin, vs, R, dec, facing, readout)

    def _front_or_back(self, x, vals, origin, vs, R, dec, facing, pos, logits, views):
        """A labelled-sides reading kept, or replaced by the reading at the half turn when FrontNet
        says the first saw the body from behind and the half turn's skeleton looks more like a front
        (its logit higher). Returns (joints, logits, views, facing) of the reading kept; the facing of
        a half-turn reading is FacingNet's turned half a turn, so the self-check's ``half_turn``
        candidate is then the first reading."""
        import torch

        from autorig.models.frontnet import front_logit
        from autorig.models.joint_decode import decode_joints
        from autorig.models.jointnet import read_canonical

        def score(p):
            return float(front_logit(self.frontnet, vals, origin[None], np.array([vs]), p[None])[0])

        first = score(pos)
        if first >= 0.0:
            return pos, logits, views, facing
        with torch.inference_mode():
            back = torch.as_tensor(facing).reshape(-1, 3) * torch.tensor([-1.0, 1.0, -1.0])
            logits_b, views_b = read_canonical(self.jointnet, x, {**dec, "facing_check": False}, back)
        pos_b = decode_joints(logits_b, vals, origin[None], np.array([vs]), R, dec, facing=back)[0]
        if score(pos_b) > first:
            return pos_b, logits_b, views_b, back
        return pos, logits, views, facing

    def predict_facing(self, vals, vs: float):
        """(1, R, R, R) SDF tensor -> (1, 3) FacingNet forward direction, or None without a FacingNet."""
        if self.facingnet is None:
            return None
        from autorig.models.facingnet import facing_from_sdf

        try:
            return facing_from_sdf(self.facingnet, vals, vs)
        except ValueError as e:
            raise InputError(str(e)) from None

    def predict_rotations(self, joints: np.ndarray, **_) -> np.ndarray:
        """Posed joints (22, 3) -> global rotations (22, 3, 3), averaged over the symmetry
        views the checkpoint asks for (``config.predict``; none: one view)."""
        from autorig.models.rotnet import rotations_over_views

        views = getattr(self.rotnet, "predict", None) or {}
        # float64 and projected onto SO(3), so the LBS and exported quaternions are exact rotations
        return rotations_over_views(self.rotnet, joints, int(views.get("yaw_views", 1)),
                                    bool(views.get("mirror", False)))

    def predict_weights(self, verts: np.ndarray, faces: np.ndarray, bone_dist: np.ndarray,
                        joints: np.ndarray, tables=None) -> np.ndarray:
        """Working mesh (W, 3)/(G, 3), bone distances (W, 26), joints (22, 3) -> weights (W, 22).

        ``tables``: :func:`autorig.models.skinnet.skinnet_tables` of the mesh, when already computed."""
        import torch

        from autorig.models.skinnet import collate_graphs, skinnet_item

        hp = self.skinnet.hparams
        g = collate_graphs([skinnet_item(verts, faces, bone_dist, joints, int(hp.get("knn", 8)),
                                         float(hp.get("tau", 0.02)), tables=tables)])["graph"].to(self.device)
        with torch.inference_mode():
            logp = self.skinnet(g)
        return logp.double().exp().cpu().numpy()


class ViewReadout:
    """What JointNet's test-time views say one by one, for the self-check.

    ``views``: a callable giving the views' logits, each (1, 22, r, r, r) in the input's frame with
    the input's side names (computed when first asked: a rig whose self-check never asks costs
    nothing); ``groups``: second-try candidate name -> the views whose mean it decodes;
    ``extra``: a callable giving more ``(name, logits)`` candidates (other readings of the network),
    or None; ``refine``: joints (22, 3) -> joints (22, 3), what the first rig's decoded joints went
    through after the decoder (RefineNet), so each candidate is read as the first rig was, or None.
    :meth:`peaks` is cheap (one argmax per view and heatmap); :meth:`alternatives` runs the decoder
    once per candidate and is called only by the second try.
    """

    def __init__(self, views, groups: dict, vals, origin, voxel_size: float, resolution: int, decode_cfg: dict,
                 facing, extra=None, refine=None):
        self._views_fn, self._views = views, None
        self.groups, self.extra, self.refine = dict(groups), extra, refine
        self.vals, self.origin = vals, origin
        self.voxel_size, self.resolution, self.decode_cfg, self.facing = float(voxel_size), int(resolution), \
            decode_cfg, facing

    @classmethod
    def of_tta(cls, halves, vals, origin, voxel_size, resolution, decode_cfg, facing, refine=None) -> "ViewReadout":
        """The eight grid symmetries of an unlabelled network, from :func:`~autorig.models.jointnet.tta_halves`:
        candidates ``views_plain`` (the four quarter turns) and ``views_mirrored``."""
        from autorig.models.jointnet import tta_aligned_views

        return cls(lambda: tta_aligned_views(*halves), {"views_plain": range(4), "views_mirrored": range(4, 8)},
                   vals, origin, voxel_size, resolution, decode_cfg, facing, refine=refine)

    @classmethod
    def of_canonical(cls, model, x, views, vals, origin, voxel_size, resolution, decode_cfg, facing,
                     refine=None) -> "ViewReadout":
        """A labelled-sides network read in FacingNet's quarter turn (:func:`~autorig.models.jointnet.read_canonical`):
        its plain and mirrored views (candidates ``views_plain``, ``views_mirrored``), and the reading
        at the opposite facing (``half_turn``: FacingNet wrong by a half turn names every side the
        wrong way round)."""
        import torch

        from autorig.models.jointnet import read_canonical

        def half_turn():
            f = torch.as_tensor(facing).reshape(-1, 3)
            f = f * f.new_tensor([-1.0, 1.0, -1.0])     # turned half a turn about the vertical
            with torch.inference_mode():
                return [("half_turn", read_canonical(model, x, {**decode_cfg, "facing_check": False}, f)[0])]

        groups = {"views_plain": [0], "views_mirrored": [1]} if len(views) == 2 else {}
        return cls(lambda: views, groups, vals, origin, voxel_size, resolution, decode_cfg, facing, extra=half_turn,
                   refine=refine)

    @property
    def heatmap_voxel(self) -> float:
        """Heatmap voxel size, network units (two input voxels)."""
        return 2.0 * self.voxel_size

    def views(self) -> list:
        if self._views is None:
            self._views = list(self._views_fn())
        return self._views

    def peaks(self) -> np.ndarray:
        """(K, 22, 3) each view's own per-heatmap peak (occupied voxels only), network frame."""
        import torch

        from autorig.models.jointnet import decode_heatmaps, heatmap_to_world, occupancy_mask

        vs = np.array([self.voxel_size])
        with torch.inference_mode():
            mask = occupancy_mask(self.vals, torch.as_tensor(vs, dtype=self.vals.dtype),
                                  float(self.decode_cfg.get("margin_voxels", 1.0)))
            idx = [decode_heatmaps(v, mask).cpu().numpy() for v in self.views()]
        return np.concatenate([heatmap_to_world(i, self.origin, vs, self.resolution) for i in idx])

    def alternatives(self) -> list[tuple[str, np.ndarray]]:
        """The joints (22, 3) of each candidate: its views' mean (:attr:`groups`), then :attr:`extra`'s."""
        import torch

        from autorig.models.joint_decode import decode_joints

        with torch.inference_mode():
            v = self.views()
            logits = [(name, sum(v[i] for i in idx) / len(idx)) for name, idx in self.groups.items()]
            if self.extra is not None:
                logits += list(self.extra())
        out = [(name, decode_joints(lg, self.vals, self.origin, np.array([self.voxel_size]), self.resolution,
                                    self.decode_cfg, facing=self.facing)[0]) for name, lg in logits]
        return out if self.refine is None else [(name, self.refine(pos)) for name, pos in out]


def _default_weights():
    """The shipped checkpoints, via ``autorig.weights.load_default_weights``."""
    try:
        from autorig.weights import load_default_weights
    except ImportError:
        load_default_weights = None
    if load_default_weights is None:
        raise InputError("this autorig install has no shipped weights yet; pass --weights DIR with "
                         "jointnet.pt, rotnet.pt and skinnet.pt")
    return load_default_weights(), "shipped"
