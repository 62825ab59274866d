"""The ``network`` estimator: runs a shipped ``.onnx`` in onnxruntime. Never imports torch.

    get_estimator("network")                 # the shipped default model
    get_estimator("network", model=PATH)     # another .onnx, with its card PATH.json beside it

The card's sha256 must match the ``.onnx`` file, or loading fails (a model swapped or corrupted
on disk is refused, not run). Per-session σ: the network gives none, so ``position_std_m`` (m) /
``rotation_std_deg`` (deg), per internal {W} axis, are the card's ``sigma``: the per-axis RMSE
measured at export on a held-out split (``sigma.py``). A card from before that carries none falls
back to its scoreboard's held-out ``desk`` RMSE, and to NaN without either. ``extras`` names the
model and its sha256 for provenance.

That σ holds only on sessions like the held-out split. Outside its training domain a network can
be wrong with no sign of it in its output: the ``paper`` network, trained at one placement,
returns that placement's orientation wherever the device stands (17° off on a new desk, against a
calibrated 0.3°). So each estimate is checked against a robust rigid fit of the same presses
(``canonical.gn_fit``, the geometric model vectorised): when they differ on some axis by more than
3σ of the difference (the card's σ and the rigid fit's own typical error, ``RIGID_FIT_STD``, in
quadrature), the network is off its domain and each σ becomes the larger of the card's, the
difference and the rigid fit's typical error, with a warning; one session cannot say which of the
two is wrong. Inside that, the card's σ stands (``extras["off_domain"]`` says which).
"""
from __future__ import annotations

import hashlib
import json
from importlib import resources
from pathlib import Path
from typing import Sequence

import numpy as np
import onnxruntime as ort
from scipy.spatial.transform import Rotation

from hapticalign.core import Estimate, Pose, Press
from hapticalign.errors import ConfigError, InputError
from hapticalign.models.estimators import Estimator, validate_presses
from hapticalign.models.network import canonical, inputs, recipes

# The rigid fit's typical error per internal {W} axis on field-noise sessions (m, deg): geometric's
# RMSE on held-out desk placements, 13.6 mm and 2.9° (docs/benchmarks.md, bench accuracy), over √3.
RIGID_FIT_STD = (0.0079, 1.7)
OFF_DOMAIN_Z = 3.0

# A package of its own, found like the schemas: importlib.resources, in a checkout and a wheel alike.
SHIPPED_DIR = Path(str(resources.files("hapticalign.models.shipped")))
DEFAULT_MODEL = SHIPPED_DIR / "hybrid.onnx"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load_card(model_path: str | Path) -> dict:
    """Read and check the card beside ``model_path``; ConfigError naming the file when unusable."""
    p = Path(model_path)
    if not p.exists():
        raise ConfigError(f"network model {p} does not exist")
    card_p = p.with_suffix(".json")
    if not card_p.exists():
        raise ConfigError(f"network model {p}: no model card {card_p.name} beside it")
    try:
        card = json.loads(card_p.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"model card {card_p}: not JSON ({exc})") from None
    for key in ("sha256", "recipe", "input", "output"):
        if key not in card:
            raise ConfigError(f"model card {card_p}: missing {key!r}")
    digest = _sha256(p)
    if digest != card["sha256"]:
        raise ConfigError(f"network model {p}: sha256 {digest[:12]}… does not match its card's {card['sha256'][:12]}…")
    recipes.check_recipe(card["recipe"])
    return card


class NetworkEstimator(Estimator):
    """T_W_D from 6–9 presses with a shipped network (see the module docstring)."""

    name = "network"

    def __init__(self, model: str | Path | None = None, threads: int = 1):
        self.model_path = Path(model) if model is not None else DEFAULT_MODEL
        self.card = load_card(self.model_path)
        self.recipe = self.card["recipe"]
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        try:
            self.session = ort.InferenceSession(str(self.model_path), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own types for a broken graph
            raise ConfigError(f"network model {self.model_path}: onnxruntime cannot load it ({exc})") from None
        self.input_name = self.session.get_inputs()[0].name
        cal = self.card.get("sigma")
        if cal:
            pos_std, rot_std = cal["position_m"], cal["rotation_deg"]
        else:
            board = self.card.get("scoreboard") or {}
            pos_std, rot_std = board.get("position_rmse_m", [np.nan] * 3), board.get("rotation_rmse_deg", [np.nan] * 3)
        self.position_std_m = np.asarray(pos_std, dtype=float)
        self.rotation_std_deg = np.asarray(rot_std, dtype=float)

    def encode(self, hmd_W, fingertip_W, pen_position_D, pen_quat_D, counts) -> recipes.Encoded:
        return recipes.encode(self.recipe, hmd_W, fingertip_W, pen_position_D, pen_quat_D, counts)

    def input_tensor(self, presses: Sequence[Press]) -> np.ndarray:
        """The (1, 10, 13) input the network runs on for ``presses`` (the last ``MAX_PRESSES`` of them)."""
        ps = list(presses)[-inputs.MAX_PRESSES:]
        hmd, tip, pen, quat = inputs.press_arrays(ps)
        return np.asarray(self.encode(hmd[None], tip[None], pen[None], quat[None], np.array([len(ps)])).x, dtype=float)

    def run(self, x: np.ndarray) -> np.ndarray:
        """Raw network outputs for inputs (B, 10, 13) float32."""
        return self.session.run(None, {self.input_name: np.ascontiguousarray(x, dtype=np.float32)})[0]

    def estimate_batch(self, hmd_W, fingertip_W, pen_position_D, pen_quat_D, counts) -> tuple[np.ndarray, Rotation]:
        """Many sessions at once: arrays (B, ≤9, 3|4), counts (B,) → positions (B, 3) m, R_W_D (B)."""
        enc = self.encode(hmd_W, fingertip_W, pen_position_D, pen_quat_D, counts)
        return recipes.decode(self.recipe, enc, self.run(enc.x))

    def estimate(self, presses: Sequence[Press]) -> Estimate:
        validate_presses(presses)
        presses = list(presses)
        warnings = []
        if len(presses) > inputs.MAX_PRESSES:
            warnings.append(f"the network takes at most {inputs.MAX_PRESSES} presses; used the last {inputs.MAX_PRESSES} of {len(presses)}")
            presses = presses[-inputs.MAX_PRESSES :]
        hmd, tip, pen, quat = inputs.press_arrays(presses)
        if not inputs.fingertips_separated(tip):
            warnings.append(
                f"some fingertip positions are within {inputs.MIN_FINGERTIP_SEPARATION_M * 100:.1f} cm of each other; "
                "the network was trained on presses farther apart"
            )
        pos, rot = self.estimate_batch(hmd[None], tip[None], pen[None], quat[None], np.array([len(presses)]))
        if not np.all(np.isfinite(pos)):
            raise InputError("network output is not finite for these presses")
        pos_std, rot_std, off = self.sigma_off_domain(pos[0], rot[0], hmd, tip, pen, quat)
        if off:
            warnings.append(off)
        return Estimate(
            pose=Pose(rot[0], pos[0]),
            method=self.name,
            position_std_m=pos_std,
            rotation_std_deg=rot_std,
            warnings=warnings,
            extras={"model": self.model_path.name, "model_sha256": self.card["sha256"], "recipe": self.recipe,
                    "off_domain": bool(off)},
        )

    def sigma_off_domain(self, position_W, r_W_D: Rotation, hmd, tip, pen, quat):
        """Per-axis σ (m, deg; internal {W}) and a warning ("" inside the network's domain).

        Rotation difference: the left rotation vector of R_net·R_fitᵀ, in {W} as the σ is.
        """
        card_p, card_r = np.asarray(self.position_std_m, dtype=float), np.asarray(self.rotation_std_deg, dtype=float)
        r_fit, t_fit, _, _ = canonical.gn_fit(hmd[None], tip[None], pen[None], quat[None], np.array([len(tip)]))
        d_pos = np.abs(np.asarray(position_W, dtype=float) - t_fit[0])
        d_rot = np.abs(np.degrees((r_W_D * Rotation.from_matrix(r_fit[0]).inv()).as_rotvec()))
        fit_p, fit_r = RIGID_FIT_STD
        if not (np.all(np.isfinite(d_pos)) and np.all(np.isfinite(d_rot))) or not (
                np.any(d_pos > OFF_DOMAIN_Z * np.hypot(card_p, fit_p)) or np.any(d_rot > OFF_DOMAIN_Z * np.hypot(card_r, fit_r))):
            return card_p, card_r, ""
        why = (f"the network's pose differs from a rigid fit of the same presses by {np.linalg.norm(d_pos) * 1000:.1f} mm / "
               f"{np.linalg.norm(d_rot):.1f}° (beyond 3σ): these presses are unlike its training; σ raised to cover it")
        return np.fmax.reduce([card_p, d_pos, np.full(3, fit_p)]), np.fmax.reduce([card_r, d_rot, np.full(3, fit_r)]), why
