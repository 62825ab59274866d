"""Train a recipe on a built dataset (``hapticalign train``); nanoGPT-style single loop.

Resumable: ``<out>/ckpt.pt`` holds the model args, weights, optimizer state, epoch, RNG seed and
history, and is rewritten after every epoch; ``--resume`` continues from it. ``ckpt_best.pt`` is
the epoch with the lowest held-out distance RMSE so far (export either). The learning rate
follows a deterministic warmup + cosine schedule over ``epochs`` and the epoch's shuffle comes
from ``seed + epoch``, so a resumed run is the run it continues. CUDA is used when present.

Loss (sign ambiguity handled): ``paper`` — MSE on the scaled position plus
min(|q̂ − q|², |q̂ + q|²); ``refine`` — MSE on the 9 scaled correction values (translation and
6D rotation, both continuous, no sign ambiguity).
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from hapticalign.errors import ConfigError, InputError
from hapticalign.models.network import recipes
from hapticalign.models.network.dataset import load_dataset
from hapticalign.models.network.model import ModelArgs, PoseNet, count_parameters


@dataclass
class TrainConfig:
    recipe: str = "paper"
    data: str = "data/paper.npz"
    out: str = "runs/paper"
    epochs: int = 20
    batch_size: int = 512
    lr: float = 1e-3
    min_lr: float = 2e-5
    warmup_steps: int = 500
    weight_decay: float = 1e-4
    seed: int = 1
    threads: int = 2
    device: str = "auto"
    max_train: int = 0  # 0 = all
    time_budget_s: float = 0.0  # 0 = none; stops after the epoch that crosses it
    eval_max: int = 20000
    progress: bool = True
    shared: tuple = (64, 128, 256)
    head: tuple = (1024, 512, 128, 32)


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def model_args_for(cfg: TrainConfig) -> ModelArgs:
    return ModelArgs(
        shared=tuple(cfg.shared), head=tuple(cfg.head), n_out=recipes.output_size(cfg.recipe),
        masked_pool=cfg.recipe != "paper",
    )


def lr_at(step: int, total: int, cfg: TrainConfig) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    frac = min(1.0, (step - cfg.warmup_steps) / max(1, total - cfg.warmup_steps))
    return cfg.min_lr + 0.5 * (1 + math.cos(math.pi * frac)) * (cfg.lr - cfg.min_lr)


def loss_fn(recipe: str, pred: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    if recipe == "paper":
        pos = ((pred[:, :3] - y[:, :3]) ** 2).sum(-1)
        qp, qt = pred[:, 3:7], y[:, 3:7]
        quat = torch.minimum(((qp - qt) ** 2).sum(-1), ((qp + qt) ** 2).sum(-1))
        return (pos + quat).mean()
    return ((pred - y) ** 2).sum(-1).mean()


def encode_dataset(recipe: str, ds: dict, idx: np.ndarray, chunk: int = 50000) -> tuple[np.ndarray, np.ndarray, list]:
    """Encode samples ``idx`` of a dataset: inputs (S, 10, 13), targets (S, n_out), per-chunk Encoded."""
    xs, ys, encs = [], [], []
    for s in range(0, len(idx), chunk):
        i = idx[s : s + chunk]
        enc = recipes.encode(recipe, ds["hmd_W"][i], ds["fingertip_W"][i], ds["pen_position_D"][i], ds["pen_quat_D"][i], ds["counts"][i])
        xs.append(enc.x)
        ys.append(recipes.target(recipe, enc, ds["label_position_W"][i], ds["label_quat_W"][i]))
        encs.append(enc)
    return np.concatenate(xs), np.concatenate(ys), encs


@torch.no_grad()
def evaluate(model, recipe, ds, idx, device, encoded=None) -> dict:
    """Errors against the *true* T_W_D on samples ``idx``: position (mm) and geodesic angle (deg).
    ``encoded``: ``encode_dataset``'s result for ``idx`` when already computed."""
    model.eval()
    x, _, encs = encoded if encoded is not None else encode_dataset(recipe, ds, idx)
    ys = []
    for s in range(0, len(x), 8192):
        ys.append(model(torch.from_numpy(x[s : s + 8192]).to(device)).cpu().numpy())
    y = np.concatenate(ys)
    pos, rot, off = [], [], 0
    for enc in encs:
        n = len(enc.x)
        p, r = recipes.decode(recipe, enc, y[off : off + n])
        pos.append(p)
        rot.append(r.as_quat())
        off += n
    from scipy.spatial.transform import Rotation

    pos = np.concatenate(pos)
    dpos = np.linalg.norm(pos - ds["truth_position_W"][idx], axis=-1) * 1000
    ang = np.degrees((Rotation.from_quat(ds["truth_quat_W"][idx]).inv() * Rotation.from_quat(np.concatenate(rot))).magnitude())
    model.train()
    return {
        "dist_rmse_mm": float(np.sqrt(np.mean(dpos**2))),
        "dist_mean_mm": float(dpos.mean()),
        "dist_max_mm": float(dpos.max()),
        "geodesic_rmse_deg": float(np.sqrt(np.mean(ang**2))),
    }


def log(out: Path, msg: str) -> None:
    line = f"{time.strftime('%H:%M:%S')} {msg}"
    print(line, flush=True)
    with open(out / "progress.log", "a") as fh:
        fh.write(line + "\n")


def train(cfg: TrainConfig, resume: bool = False) -> dict:
    """Run (or continue) training; returns the final checkpoint dict (also written to ``<out>/ckpt.pt``)."""
    recipes.check_recipe(cfg.recipe)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(max(1, cfg.threads))
    device = pick_device(cfg.device)
    ckpt_path = out / "ckpt.pt"
    ckpt = None
    if resume and ckpt_path.exists():
        ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        saved = dict(ckpt["train_config"])
        # The run continues as configured; only the budget / progress flags may change.
        for k in ("time_budget_s", "progress", "threads", "device", "epochs"):
            saved[k] = getattr(cfg, k)
        cfg = TrainConfig(**saved)
    ds = load_dataset(cfg.data)
    train_idx = np.flatnonzero(~ds["test"])
    test_idx = np.flatnonzero(ds["test"])
    if len(train_idx) == 0 or len(test_idx) == 0:
        raise InputError(f"{cfg.data}: needs both train and test samples (has {len(train_idx)} / {len(test_idx)})")
    rng_eval = np.random.default_rng(cfg.seed)
    if cfg.max_train and cfg.max_train < len(train_idx):
        train_idx = np.sort(np.random.default_rng([cfg.seed, 1]).choice(train_idx, size=cfg.max_train, replace=False))
    eval_idx = np.sort(rng_eval.choice(test_idx, size=min(cfg.eval_max, len(test_idx)), replace=False))

    torch.manual_seed(cfg.seed)
    margs = model_args_for(cfg) if ckpt is None else ModelArgs.from_dict(ckpt["model_args"])
    model = PoseNet(margs).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    start_epoch, history, elapsed = 0, [], 0.0
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        start_epoch, history, elapsed = ckpt["epoch"], ckpt["history"], ckpt["train_time_s"]
    t0 = time.time()
    x, y, _ = encode_dataset(cfg.recipe, ds, train_idx)
    log(out, f"recipe={cfg.recipe} data={cfg.data} train={len(x)} test={len(test_idx)} params={count_parameters(model)} "
        f"device={device} threads={torch.get_num_threads()} encode_s={time.time() - t0:.1f} start_epoch={start_epoch}")
    eval_encoded = encode_dataset(cfg.recipe, ds, eval_idx)
    xt, yt = torch.from_numpy(x), torch.from_numpy(y)
    steps_per_epoch = math.ceil(len(x) / cfg.batch_size)
    total = steps_per_epoch * cfg.epochs
    from tqdm import tqdm

    for epoch in range(start_epoch, cfg.epochs):
        te = time.time()
        perm = torch.randperm(len(xt), generator=torch.Generator().manual_seed(cfg.seed * 1000 + epoch))
        running, n = 0.0, 0
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not cfg.progress,
                   mininterval=1.0 if sys.stderr.isatty() else 30.0, file=sys.stderr)
        for s in bar:
            step = epoch * steps_per_epoch + s
            for g in opt.param_groups:
                g["lr"] = lr_at(step, total, cfg)
            b = perm[s * cfg.batch_size : (s + 1) * cfg.batch_size]
            xb, yb = xt[b].to(device), yt[b].to(device)
            loss = loss_fn(cfg.recipe, model(xb), yb)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            running += float(loss.detach()) * len(b)
            n += len(b)
            if s % 50 == 0:
                bar.set_postfix(loss=f"{running / n:.3e}")
        epoch_s = time.time() - te
        elapsed += epoch_s
        metrics = evaluate(model, cfg.recipe, ds, eval_idx, device, eval_encoded)
        history.append({"epoch": epoch + 1, "train_loss": running / n, "epoch_s": round(epoch_s, 1), **metrics})
        ckpt = {
            "model_args": margs.to_dict(), "model": model.state_dict(), "optimizer": opt.state_dict(),
            "train_config": asdict(cfg), "epoch": epoch + 1, "history": history, "train_time_s": elapsed,
            "data_meta": ds["meta"],
        }
        tmp = out / "ckpt.pt.tmp"
        torch.save(ckpt, tmp)
        os.replace(tmp, ckpt_path)
        # Also keep the epoch with the lowest held-out distance RMSE (later epochs can overfit).
        if metrics["dist_rmse_mm"] <= min(h["dist_rmse_mm"] for h in history):
            torch.save(ckpt, tmp)
            os.replace(tmp, out / "ckpt_best.pt")
        log(out, json.dumps(history[-1]))
        if cfg.time_budget_s and elapsed >= cfg.time_budget_s and epoch + 1 < cfg.epochs:
            log(out, f"time budget {cfg.time_budget_s:.0f}s spent after epoch {epoch + 1}; resume with --resume")
            break
    if ckpt is None:
        raise ConfigError(f"nothing to do: checkpoint in {out} already has {start_epoch} of {cfg.epochs} epochs")
    return ckpt


def load_checkpoint(path: str | Path) -> tuple[PoseNet, dict]:
    """Rebuild the model (eval mode, CPU) from a checkpoint alone."""
    p = Path(path)
    if p.is_dir():
        p = p / "ckpt.pt"
    if not p.exists():
        raise InputError(f"no checkpoint at {p}")
    ckpt = torch.load(p, map_location="cpu", weights_only=False)
    model = PoseNet(ModelArgs.from_dict(ckpt["model_args"]))
    model.load_state_dict(ckpt["model"])
    return model.eval(), ckpt
