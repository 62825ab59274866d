"""Checkpoint → ONNX (dynamic batch axis) + model card JSON; ``hapticalign export``.

The card sits beside the ``.onnx`` (same stem, ``.json``) and holds the recipe, data profile,
seed, epochs, training time, the ``.onnx`` file's sha256, the input/output contract, the σ the
runtime reports (``sigma``: calibrated on a held-out split, ``sigma.py``) and, once
``hapticalign bench accuracy`` has run, its scoreboard figures. ``runtime`` refuses a model whose
sha256 differs from its card's.
"""
from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import numpy as np
import torch

from hapticalign.errors import InputError
from hapticalign.models.network import inputs, recipes, sigma
from hapticalign.models.network.dataset import load_dataset
from hapticalign.models.network.train import load_checkpoint

OPSET = 17
PARITY_TOLERANCE = 1e-5
INPUT_NAME = "presses"
OUTPUT_NAME = "pose"


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def contract(recipe: str) -> dict:
    """The input/output contract written into the card (what runtime and other tools rely on)."""
    rows = "hmd_W·s (3), fingertip_W·s (3), pen_position_D·s (3), pen_quat_D xyzw with w≥0 (4)"
    if recipe in ("refine", "hybrid"):
        rows = (f"hmd in pre-fit frame D0·s (3), fingertip residual in D0·{recipes.RESIDUAL_SCALE:g} (3), "
                "pen_position_D·s (3), pen_quat_D xyzw with w≥0 (4)")
    out = "T_W_D: position_W·s (3), quaternion xyzw (4, normalise)"
    if recipe in ("refine", "hybrid"):
        out = (f"T_D0_D: translation·{recipes.RESIDUAL_SCALE:g} (3), (R[:,0]−e1, R[:,1]−e2)·{recipes.ROTATION_SCALE:g} (6); "
               "T_W_D = T_W_D0 · T_D0_D")
    return {
        "input": {"name": INPUT_NAME, "shape": ["batch", inputs.ROWS, inputs.FEATURES], "dtype": "float32",
                  "rows": rows, "position_scale_s": inputs.POSITION_SCALE, "presses": [inputs.MIN_PRESSES, inputs.MAX_PRESSES],
                  "padding": "zero rows after the last press; at least one", "units": "metres before scaling"},
        "output": {"name": OUTPUT_NAME, "shape": ["batch", recipes.output_size(recipe)], "dtype": "float32", "layout": out},
    }


def export_onnx(model: torch.nn.Module, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    example = torch.zeros(2, inputs.ROWS, inputs.FEATURES)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
        torch.onnx.export(
            model.eval(), (example,), str(path), dynamo=False, opset_version=OPSET,
            input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
            dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
        )
    return path


def parity(model: torch.nn.Module, path: str | Path, n: int = 1000, seed: int = 0) -> float:
    """Max |onnxruntime − torch| over ``n`` random padded inputs."""
    import onnxruntime as ort

    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, inputs.ROWS, inputs.FEATURES)).astype(np.float32)
    counts = rng.integers(inputs.MIN_PRESSES, inputs.MAX_PRESSES + 1, size=n)
    x *= (np.arange(inputs.ROWS) < counts[:, None])[..., None]
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {INPUT_NAME: x})[0]
    with torch.no_grad():
        want = model.eval()(torch.from_numpy(x)).numpy()
    return float(np.max(np.abs(got - want)))


def calibrate_sigma(onnx_path: Path, recipe: str, data: str | Path) -> dict:
    """The card's ``sigma``: the exported model (in onnxruntime, as it ships) on the test split of
    dataset ``data`` (``sigma.calibrate``)."""
    import onnxruntime as ort

    ds = load_dataset(data)
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])

    def predict(idx):
        enc = recipes.encode(recipe, ds["hmd_W"][idx], ds["fingertip_W"][idx], ds["pen_position_D"][idx],
                             ds["pen_quat_D"][idx], ds["counts"][idx])
        y = np.concatenate([sess.run(None, {INPUT_NAME: enc.x[s : s + 8192]})[0] for s in range(0, len(enc.x), 8192)])
        return recipes.decode(recipe, enc, y)

    return sigma.calibrate(predict, ds, source=Path(data).name)


def export(checkpoint: str | Path, out: str | Path, *, name: str | None = None, notes: str = "",
           calibration: str | Path | None = None) -> dict:
    """Export a checkpoint to ``out`` (.onnx) and write its card; returns the card. ``calibration``:
    the dataset whose test split calibrates σ (default: the one the model trained on, whose test
    groups it never saw)."""
    model, ckpt = load_checkpoint(checkpoint)
    out = Path(out)
    if out.suffix != ".onnx":
        raise InputError(f"export target must end in .onnx, got {out}")
    export_onnx(model, out)
    diff = parity(model, out)
    cfg = ckpt["train_config"]
    cal = Path(calibration if calibration is not None else cfg["data"])
    if not cal.exists():
        raise InputError(f"no dataset at {cal} to calibrate σ on; pass --calibration")
    card = {
        "name": name or out.stem,
        "file": out.name,
        "sha256": sha256_file(out),
        "size_bytes": out.stat().st_size,
        "recipe": cfg["recipe"],
        "data": ckpt.get("data_meta", {}),
        "seed": cfg["seed"],
        "epochs": ckpt["epoch"],
        "epochs_planned": cfg["epochs"],
        "train_time_s": round(ckpt["train_time_s"], 1),
        "training": {k: cfg[k] for k in ("batch_size", "lr", "min_lr", "warmup_steps", "weight_decay", "threads")}
        | {"optimizer": "AdamW", "schedule": "linear warmup then cosine to min_lr, per step", "loss": loss_text(cfg["recipe"])},
        "model_args": ckpt["model_args"],
        "last_epoch": ckpt["history"][-1] if ckpt["history"] else None,
        "onnx": {"opset": OPSET, "parity_max_abs_1000": diff, "torch": torch.__version__},
        **contract(cfg["recipe"]),
        "sigma": calibrate_sigma(out, cfg["recipe"], cal),
        "scoreboard": None,
        "notes": notes,
    }
    card_path(out).write_text(json.dumps(card, indent=2) + "\n")
    return card


def loss_text(recipe: str) -> str:
    if recipe == "paper":
        return "|p̂−p|² (scaled) + min(|q̂−q|², |q̂+q|²)"
    return "|ŷ−y|² over the 9 scaled correction values"


def card_path(onnx_path: str | Path) -> Path:
    return Path(onnx_path).with_suffix(".json")
