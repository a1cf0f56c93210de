"""Interpolate two gradient networks of the same architecture ("model soup"), issue 19.

Writes ``(1 - alpha) * A + alpha * B`` for every floating-point tensor of the gradient network
(integer buffers, e.g. BatchNorm's batch counter, are taken from B), with A's refiner attached
unchanged. A fine-tune that starts from A stays in A's basin, so the line between the two is
a family of networks that trades A's domain against B's without training.

    python tools/experiments/weights_soup.py assets/weights/gradnet.pt \\
        data-cache/runs/ft-mixall/gradnet.pt 0.5 /tmp/soup5.pt
"""
from __future__ import annotations

import argparse

import torch


def soup(a: dict, b: dict, alpha: float) -> dict:
    """The weights file ``(1 - alpha) * a + alpha * b`` (both as loaded by ``torch.load``)."""
    if a["spec"] != b["spec"]:
        raise SystemExit(f"the two networks differ in architecture: {a['spec']} vs {b['spec']}")
    state = {}
    for key, va in a["state_dict"].items():
        vb = b["state_dict"][key]
        state[key] = ((1 - alpha) * va.double() + alpha * vb.double()).to(va.dtype) \
            if va.is_floating_point() else vb.clone()
    out = dict(b)
    out["state_dict"] = state
    out["meta"] = dict(b.get("meta", {}), soup={"alpha": alpha})
    if "refiner" in a:
        out["refiner"] = a["refiner"]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a", help="weights A (its refiner is kept)")
    ap.add_argument("b", help="weights B (a fine-tune of A)")
    ap.add_argument("alpha", type=float, help="0 = A, 1 = B")
    ap.add_argument("out")
    args = ap.parse_args()
    load = lambda p: torch.load(p, map_location="cpu", weights_only=False)  # noqa: E731
    torch.save(soup(load(args.a), load(args.b), args.alpha), args.out)
    print(f"{args.out}: {1 - args.alpha:.2f} x {args.a} + {args.alpha:.2f} x {args.b}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
