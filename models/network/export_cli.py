"""``hapticalign export``: checkpoint → ONNX with a dynamic batch axis + model card beside it."""
from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument("checkpoint", help="run folder or ckpt.pt")
    p.add_argument("--out", required=True, help="target .onnx (the card is written beside it as .json)")
    p.add_argument("--name", default=None)
    p.add_argument("--notes", default="")
    p.add_argument("--calibration", default=None,
                   help="dataset whose test split calibrates the σ the runtime reports [the training dataset]")


def run(args) -> int:
    from hapticalign.models.network.export import PARITY_TOLERANCE, export

    card = export(args.checkpoint, args.out, name=args.name, notes=args.notes, calibration=args.calibration)
    diff = card["onnx"]["parity_max_abs_1000"]
    print(f"wrote {args.out} ({card['size_bytes']} bytes, sha256 {card['sha256'][:16]}…); "
          f"onnxruntime vs torch max |Δ| on 1000 inputs: {diff:.2e}; σ per {{W}} axis "
          + " ".join(f"{v * 1000:.2f}" for v in card["sigma"]["position_m"]) + " mm, "
          + " ".join(f"{v:.2f}" for v in card["sigma"]["rotation_deg"]) + f" ° (from {card['sigma']['calibration_data']})")
    return 0 if diff <= PARITY_TOLERANCE else 1
