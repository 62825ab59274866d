"""``hapticalign train``: train a recipe on a dataset, resumable from ``<out>/ckpt.pt``."""
from __future__ import annotations

from hapticalign.models.network.train import TrainConfig


def add_arguments(p) -> None:
    d = TrainConfig()
    p.add_argument("--recipe", choices=("paper", "refine", "hybrid"), default=d.recipe)
    p.add_argument("--data", default=d.data, help="dataset .npz from `hapticalign dataset build`")
    p.add_argument("--out", default=d.out, help="run folder (checkpoint, progress.log)")
    p.add_argument("--epochs", type=int, default=d.epochs)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--warmup-steps", type=int, default=d.warmup_steps)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--threads", type=int, default=d.threads, help="torch CPU threads")
    p.add_argument("--device", default=d.device, help="auto (CUDA when present), cpu, cuda")
    p.add_argument("--max-train", type=int, default=0, help="use a seeded random subset of N training samples (0: all)")
    p.add_argument("--time-budget", type=float, default=0.0, help="stop after the epoch that passes this many seconds")
    p.add_argument("--shared", type=int, nargs="+", default=list(d.shared), help="shared-MLP widths")
    p.add_argument("--head", type=int, nargs="+", default=list(d.head), help="dense head widths")
    p.add_argument("--resume", action="store_true", help="continue from <out>/ckpt.pt")
    p.add_argument("--no-progress", action="store_true")


def run(args) -> int:
    from hapticalign.models.network.train import train

    cfg = TrainConfig(
        recipe=args.recipe, data=args.data, out=args.out, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
        warmup_steps=args.warmup_steps, seed=args.seed, threads=args.threads, device=args.device,
        max_train=args.max_train, time_budget_s=args.time_budget, progress=not args.no_progress,
        shared=tuple(args.shared), head=tuple(args.head),
    )
    ckpt = train(cfg, resume=args.resume)
    last = ckpt["history"][-1]
    print(f"epoch {ckpt['epoch']}: test distance RMSE {last['dist_rmse_mm']:.3f} mm, geodesic RMSE "
          f"{last['geodesic_rmse_deg']:.3f}° (training time {ckpt['train_time_s']:.0f} s)")
    return 0
