"""``finger3d eval-match PROTOCOL``: the paper's matching experiments with NBIS.

Protocols:

- ``fvc``    matcher validation on FVC2002 DB2_B (assets/real/fvc2002_db2b, FVC protocol);
- ``unsw``   UNSW-like synthetic set (``--data``, written by ``finger3d synth`` or
  ``finger3d report``): CL-C per pose and CL-CL per pose pair, raw/unwarp/rotate/rotate+unwarp;
- ``cl2c``   PolyU-CL2C-like synthetic set: CL-C and CL-CL, raw and unwarp;
- ``unwarp`` unwarping comparison on a UNSW-like set: raw, non-parametric, cylindrical,
  ellipsoidal (EER and time per image);
- ``ds1``    real ds1 views vs the device's print of the other capture.

Writes to ``--out``: ``<protocol>_scores.csv`` (exact pair list with every method's score),
``<protocol>.json`` (EER tables), ``<protocol>.md`` (tables) and ROC/DET figures.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "matching experiments (FVC validation, UNSW-like, CL2C-like, unwarp comparison, real ds1)"
PROTOCOLS = ("fvc", "unsw", "cl2c", "unwarp", "ds1")
SOURCES = ("pipeline", "oracle", "truth-uv")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("protocol", choices=PROTOCOLS, help="which experiment")
    parser.add_argument("--data", type=Path, default=None,
                        help="dataset folder (manifest.csv) for unsw/cl2c/unwarp; FVC or ds1 folder otherwise")
    parser.add_argument("--source", choices=SOURCES, default="pipeline",
                        help="prints from the pipeline (network), the oracle (true shape through the "
                             "project's unwarping) or truth-uv (exact unwarp from the truth uv map)")
    parser.add_argument("--methods", default=None,
                        help="comma-separated methods (default: the paper's for the protocol)")
    parser.add_argument("--out", type=Path, default=None, help="folder for CSV, JSON, Markdown, figures")
    parser.add_argument("--workers", type=int, default=0, help="Dask local worker processes (0: serial)")
    parser.add_argument("--scheduler", default=None, help="Dask scheduler address (instead of local workers)")
    parser.add_argument("--weights", type=Path, default=None, help="network weights (pipeline source)")
    parser.add_argument("--fingers", type=int, default=None,
                        help="use only the first N fingers of the synthetic set (default: all)")
    parser.add_argument("--roll", choices=("rig", "estimated"), default="rig",
                        help="roll of the rotate methods: the rig's known camera angles (front 0, "
                             "right +45, left -45 deg; the paper's protocol) or estimated from "
                             "each reconstructed shape (default: rig)")
    parser.add_argument("--synthetic-scale", choices=("true-ppi", "period-rule"), default="true-ppi",
                        help="unsw/cl2c/unwarp: scale the synthetic photos by their camera's true "
                             "ppi (as a rig knows it; default, as the report) or the period rule")
    parser.add_argument("--rig", default=None, metavar="NAME|FILE",
                        help="ds1: the rig profile that scales the photos (default: the bundled ds1)")
    parser.add_argument("--ppi-rule", action="store_true",
                        help="ds1: no rig, the ridge-period rule scales each photo")


def _source(name: str, contact_scale: float, weights: Path | None, roll: str = "rig",
            true_ppi: bool = True):
    from ..evaluation import verification as v

    if name == "truth-uv":
        return v.TruthUvSource(contact_scale=contact_scale)
    config = None
    if weights is not None:
        import dataclasses

        from ..config import PipelineConfig
        cfg = PipelineConfig()
        config = dataclasses.replace(cfg, network=dataclasses.replace(cfg.network, weights=weights))
    pose_roll = v.POSE_ROLL_DEG if roll == "rig" else None
    if name == "oracle":
        return v.OracleSource(config=config, contact_scale=contact_scale, pose_roll=pose_roll,
                              true_ppi=true_ppi)
    return v.PipelineSource(config=config, contact_scale=contact_scale, pose_roll=pose_roll,
                            true_ppi=true_ppi)


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from ..errors import ConfigError
    from ..evaluation import report as rp
    from ..evaluation import verification as v
    from ..evaluation.protocols import first_fingers, load_manifest
    from ..io import check_writable_dir, write_bytes_atomic, write_json_atomic

    out = check_writable_dir(args.out) if args.out else None
    methods = tuple(args.methods.split(",")) if args.methods else None
    if args.workers < 0:
        raise ConfigError(f"--workers must be >= 0, got {args.workers}")
    if args.fingers is not None and args.fingers < 2:
        raise ConfigError(f"--fingers must be >= 2 (impostor pairs need two fingers), got {args.fingers}")
    tables, paper = [], []
    with v.Runner(args.workers, args.scheduler) as runner:
        if args.protocol == "fvc":
            r = v.fvc_validation(args.data or v.FVC_ROOT)
            g, i = r.scored.select()
            print(f"FVC2002 DB2_B ({r.n_images} images, {g.size} genuine, {i.size} impostor): "
                  f"EER {r.eer.percent:.2f}% (FVC interval {100 * r.eer.low:.2f}-{100 * r.eer.high:.2f}%), "
                  f"threshold {r.eer.threshold:.1f}")
            if out:
                write_json_atomic(out / "fvc.json", {"eer": r.eer.eer, "low": r.eer.low, "high": r.eer.high,
                                                     "threshold": r.eer.threshold, "genuine": int(g.size),
                                                     "impostor": int(i.size)})
            return 0
        if args.protocol == "ds1":
            if args.source != "pipeline":
                raise ConfigError("eval-match ds1 runs the pipeline source only (no ground truth)")
            src = _source(args.source, 1.0, args.weights, args.roll, true_ppi=False)
            src = dataclasses.replace(src, pose_roll=None, rig=None if args.ppi_rule else (args.rig or "ds1"))
            res = v.ds1_experiment(src, args.data or v.DS1_ROOT, methods or v.MATCHING_METHODS, runner)
            tables.append(("ds1", res.table, None))
            print(rp.ds1_markdown(res))
        else:
            if args.data is None:
                raise ConfigError(f"eval-match {args.protocol} needs --data (a folder with manifest.csv)")
            samples = first_fingers(load_manifest(args.data), args.fingers)
            src = _source(args.source, 1.0, args.weights, args.roll,
                          true_ppi=args.synthetic_scale == "true-ppi")
            default = {"unsw": v.MATCHING_METHODS, "cl2c": ("raw", "ellipsoidal"),
                       "unwarp": v.UNWARP_METHODS}[args.protocol]
            if args.source == "truth-uv":
                default = ("raw", "exact")
            ms = methods or default
            if args.protocol == "cl2c":
                samples = [s for s in samples if s.kind == "contact" or s.view == "front"]
            templates = v.build_templates(samples, src, ms, runner, progress=lambda m: print(m, file=sys.stderr))
            if templates.errors:
                print(f"{len(templates.errors)} samples failed (their pairs score 0): "
                      f"{next(iter(templates.errors.items()))}", file=sys.stderr)
            if args.protocol == "unsw":
                res = v.unsw_experiment(samples, templates, ms, runner)
                tables += [("unsw_cl_c", res.cl_c, rp.PAPER_CL_C), ("unsw_cl_cl", res.cl_cl, rp.PAPER_CL_CL)]
                if "rotate+unwarp" in res.cl_c.columns:
                    checks = rp.claim_checks(res.cl_c, res.cl_cl, templates.label) + \
                        rp.goal_checks(res.cl_c, res.cl_cl, templates.label)
                    print("\n".join(rp.checks_markdown(checks)) + "\n")
            elif args.protocol == "cl2c":
                res = v.cl2c_experiment(samples, templates, ms, runner)
                tables.append(("cl2c", res.table, rp.PAPER_CL2C))
            else:
                res = v.unwarp_comparison(samples, templates, ms, runner)
                tables.append(("unwarp", res.table, rp.PAPER_UNWARP))
                print("seconds per image (wall): " + ", ".join(f"{k} {s:.3f}" for k, s in res.seconds_per_image.items()))
                print("seconds per image (CPU): " + ", ".join(f"{k} {s:.3f}" for k, s in res.cpu_per_image.items()))
    md = []
    for name, table, ref in tables:
        md.append(f"## {table.title}\n\n{rp.markdown_table(table, ref)}\n")
        if out:
            v.save_scores(out / f"{name}_scores.csv", table)
            from ..evaluation.protocols import write_pairs
            write_pairs(out / f"{name}_pairs.csv", table.scored[table.columns[0]].pairs)
            write_json_atomic(out / f"{name}.json", table.as_dict())
            for row in table.rows:
                rp.plot_roc_det(table, row, out / f"{name}_roc_{row.replace(' ', '_')}")
    text = "\n".join(md)
    print(text)
    if out:
        write_bytes_atomic(out / f"{args.protocol}.md", text.encode())
    return 0
