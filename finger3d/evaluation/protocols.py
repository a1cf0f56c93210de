"""Matching protocols: which comparisons are genuine and which impostor, saved as CSV.

A protocol is a list of :class:`Pair` (probe id, reference id, genuine flag, group label);
ids are sample keys (strings) of a :class:`SampleSet`. Every list is built deterministically
(sorted keys, fixed seeds where sampling is involved), so the same call gives the same CSV.

Protocols here:

- :func:`fvc_pairs` — FVC2002 (Maio et al. 2002): all impression pairs i<j of each finger
  (genuine), first impression of each finger against the first of every other (impostor).
- :func:`unsw_cl_c_pairs` — UNSW-like contactless-contact: every first-capture contactless
  image of each pose against the first contact print of every finger (paper section 4.4.1).
- :func:`unsw_cl_cl_pairs` — UNSW-like contactless-contactless: capture 1 (reference) of every
  finger and pose against capture 2 (probe) of every finger and pose; same finger = genuine
  for any pose pair (nine pose groups).
- :func:`cl2c_pairs` — PolyU-CL2C-like: 6 front captures and 6 contact prints per finger;
  CL-C all captures x all contact prints; CL-CL all unordered pairs of contactless captures.
"""
from __future__ import annotations

import csv
import itertools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

POSES = ("front", "right", "left")


@dataclass(frozen=True)
class Pair:
    """One comparison: ``probe`` against ``reference`` (sample keys)."""

    probe: str
    reference: str
    genuine: bool
    group: str = "all"


@dataclass(frozen=True)
class Sample:
    """One image of a protocol: key, path, finger id, capture number, view/pose, kind
    (contactless | contact), and (optionally) the ground-truth file."""

    key: str
    image: str
    finger: str
    capture: int
    view: str
    kind: str
    truth: str | None = None


# ----------------------------------------------------------------------------- CSV
PAIR_FIELDS = ("probe", "reference", "genuine", "group")


def write_pairs(path: str | os.PathLike, pairs: Sequence[Pair]) -> Path:
    """Write pairs as CSV (probe,reference,genuine,group; genuine is 1/0), atomically."""
    from ..io import atomic_path
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(PAIR_FIELDS)
            for p in pairs:
                w.writerow((p.probe, p.reference, int(p.genuine), p.group))
    return Path(path)


def read_pairs(path: str | os.PathLike) -> list[Pair]:
    """Read a CSV written by :func:`write_pairs`."""
    with open(path, newline="") as fh:
        return [Pair(r["probe"], r["reference"], r["genuine"] in ("1", "True", "true"), r["group"])
                for r in csv.DictReader(fh)]


def count(pairs: Iterable[Pair]) -> tuple[int, int]:
    """(number of genuine, number of impostor) pairs."""
    g = i = 0
    for p in pairs:
        if p.genuine:
            g += 1
        else:
            i += 1
    return g, i


# ----------------------------------------------------------------------------- FVC2002
FVC_PPI = 569.0


def fvc_samples(root: str | os.PathLike) -> list[Sample]:
    """Samples of an FVC set laid out as ``<finger>_<impression>.png`` (sorted)."""
    out = []
    for p in sorted(Path(root).glob("*_*.png"), key=lambda q: tuple(int(s) for s in q.stem.split("_"))):
        finger, imp = p.stem.split("_")
        out.append(Sample(p.stem, str(p), finger, int(imp), "contact", "contact"))
    if not out:
        from ..errors import InputNotFoundError
        raise InputNotFoundError("no <finger>_<impression>.png images found", root)
    return out


def fvc_pairs(samples: Sequence[Sample]) -> list[Pair]:
    """FVC protocol: genuine = every impression pair i<j of a finger (10 fingers x 8
    impressions: 280); impostor = impression 1 of each finger vs impression 1 of every other
    finger, each unordered pair once (45)."""
    by_finger: dict[str, list[Sample]] = {}
    for s in samples:
        by_finger.setdefault(s.finger, []).append(s)
    fingers = sorted(by_finger, key=lambda f: (len(f), f))
    pairs = []
    for f in fingers:
        imps = sorted(by_finger[f], key=lambda s: s.capture)
        for a, b in itertools.combinations(imps, 2):
            pairs.append(Pair(a.key, b.key, True, "genuine"))
    firsts = [min(by_finger[f], key=lambda s: s.capture) for f in fingers]
    for a, b in itertools.combinations(firsts, 2):
        pairs.append(Pair(a.key, b.key, False, "impostor"))
    return pairs


# ----------------------------------------------------------------------------- synthetic sets
def load_manifest(root: str | os.PathLike) -> list[Sample]:
    """Samples of a dataset written by ``finger3d synth`` (``manifest.csv`` with columns
    image,truth,finger,capture,view,kind; paths relative to ``root``). Master prints are
    skipped. Keys are ``<kind>/<finger>/<view>/<capture>`` so they sort and read well."""
    root = Path(root)
    path = root / "manifest.csv"
    if not path.exists():
        from ..errors import InputNotFoundError
        raise InputNotFoundError("no manifest.csv (write one with `finger3d synth`)", root)
    out = []
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            kind = r["kind"].strip()
            if kind not in ("contactless", "contact"):
                continue
            view = r["view"].strip() or kind
            finger, capture = str(r["finger"]).strip(), int(r["capture"])
            truth = r.get("truth") or None
            out.append(Sample(f"{kind}/{finger}/{view}/{capture}", str(root / r["image"]), finger, capture,
                              view, kind, str(root / truth) if truth else None))
    out.sort(key=lambda s: (s.kind, _finger_order(s.finger), s.view, s.capture))
    return out


def _finger_order(f: str) -> tuple:
    return (0, int(f), "") if f.isdigit() else (1, 0, f)


def _fingers(samples: Sequence[Sample]) -> list[str]:
    return sorted({s.finger for s in samples}, key=_finger_order)


def _nth_capture(samples: Sequence[Sample], kind: str, finger: str, view: str | None, n: int) -> Sample | None:
    """The ``n``-th (0-based, by capture number) sample of a finger/kind/view, or None."""
    c = sorted((s for s in samples if s.kind == kind and s.finger == finger and (view is None or s.view == view)),
               key=lambda s: s.capture)
    return c[n] if len(c) > n else None


def unsw_cl_c_pairs(samples: Sequence[Sample], poses: Sequence[str] = POSES) -> list[Pair]:
    """UNSW-like contactless-contact (paper 4.4.1): the first contactless capture of each finger
    in each pose (probe) against the first contact print of every finger (reference). Per pose
    F genuine and F(F-1) impostor pairs; group = the pose."""
    fingers = _fingers(samples)
    refs = {f: _nth_capture(samples, "contact", f, None, 0) for f in fingers}
    pairs = []
    for pose in poses:
        for fp in fingers:
            probe = _nth_capture(samples, "contactless", fp, pose, 0)
            if probe is None:
                continue
            for fr in fingers:
                if refs[fr] is not None:
                    pairs.append(Pair(probe.key, refs[fr].key, fp == fr, pose))
    return pairs


def unsw_cl_cl_pairs(samples: Sequence[Sample], poses: Sequence[str] = POSES) -> list[Pair]:
    """UNSW-like contactless-contactless (paper 4.4.1): the second capture (probe, 'input') of
    every finger and pose against the first capture (reference) of every finger and pose: 9F^2
    pairs, 9F genuine (same finger, any poses). group = ``"<probe pose>-<reference pose>"``."""
    fingers = _fingers(samples)
    first = {(f, v): _nth_capture(samples, "contactless", f, v, 0) for f in fingers for v in poses}
    second = {(f, v): _nth_capture(samples, "contactless", f, v, 1) for f in fingers for v in poses}
    pairs = []
    for pp in poses:
        for pr in poses:
            for fp in fingers:
                probe = second[(fp, pp)]
                if probe is None:
                    continue
                for fr in fingers:
                    ref = first[(fr, pr)]
                    if ref is not None:
                        pairs.append(Pair(probe.key, ref.key, fp == fr, f"{pp}-{pr}"))
    return pairs


def cl2c_pairs(samples: Sequence[Sample], view: str = "front") -> tuple[list[Pair], list[Pair]]:
    """PolyU-CL2C-like (paper 4.4.1), ``(cl_c, cl_cl)``: CL-C = every contactless capture against
    every contact print (F*6*6 genuine, F*6*(F-1)*6 impostor); CL-CL = every unordered pair of
    contactless captures (F*15 genuine, 6F(6F-1)/2 - 15F impostor)."""
    cl = [s for s in samples if s.kind == "contactless" and s.view == view]
    ct = [s for s in samples if s.kind == "contact"]
    cl_c = [Pair(a.key, b.key, a.finger == b.finger, "CL-C") for a in cl for b in ct]
    cl_cl = [Pair(a.key, b.key, a.finger == b.finger, "CL-CL") for a, b in itertools.combinations(cl, 2)]
    return cl_c, cl_cl


def subsample_impostors(pairs: Sequence[Pair], max_per_group: int | None, seed: int = 0) -> list[Pair]:
    """Keep every genuine pair and at most ``max_per_group`` impostor pairs per group, drawn
    with ``numpy.random.default_rng(seed)`` (order preserved). None keeps everything."""
    if max_per_group is None:
        return list(pairs)
    import numpy as np

    rng = np.random.default_rng(seed)
    by_group: dict[str, list[int]] = {}
    for k, p in enumerate(pairs):
        if not p.genuine:
            by_group.setdefault(p.group, []).append(k)
    drop: set[int] = set()
    for g in sorted(by_group):
        ks = by_group[g]
        if len(ks) > max_per_group:
            keep = set(rng.choice(len(ks), max_per_group, replace=False).tolist())
            drop.update(k for j, k in enumerate(ks) if j not in keep)
    return [p for k, p in enumerate(pairs) if k not in drop]


# ----------------------------------------------------------------------------- real ds1
DS1_SIRE_PERIOD_PX = 9.1   # the data notes'; 8.9 px measured in the prints' central disk


def ds1_samples(root: str | os.PathLike) -> list[Sample]:
    """ds1 set: raw views ``raw/[<s>/]<s>_<f>_1_<view>.png`` (contactless, capture 1) and the
    device's unwrapped prints ``sire/[<s>/]SIRE-<s>_<f>_<c>.png|bmp`` (kind 'contact', view
    'sire'). Reads both the shipped half-size layout (assets/real/ds1, flat folders) and the
    data set's own (one folder per subject, full-size photos, BMP prints). Finger id is
    ``<s>_<f>``; only fingers with raw views are kept."""
    root = Path(root)
    out = []
    for p in sorted((root / "raw").rglob("*_*_*_*.png"), key=lambda q: q.name):
        s, f, c, v = p.stem.split("_")
        out.append(Sample(f"raw/{s}_{f}/{v}/{c}", str(p), f"{s}_{f}", int(c), v, "contactless"))
    fingers = {s.finger for s in out}
    sire = [p for p in (root / "sire").rglob("SIRE-*_*_*.*") if p.suffix.lower() in (".png", ".bmp")]
    for p in sorted(sire, key=lambda q: q.name):
        s, f, c = p.stem[len("SIRE-"):].split("_")
        if f"{s}_{f}" in fingers:
            out.append(Sample(f"sire/{s}_{f}/{c}", str(p), f"{s}_{f}", int(c), "sire", "contact"))
    if not out:
        from ..errors import InputNotFoundError
        raise InputNotFoundError("no ds1 raw/ and sire/ images found", root)
    return out


def ds1_pairs(samples: Sequence[Sample], views: Sequence[str] = ("0", "1", "2"),
              reference_capture: int = 2) -> list[Pair]:
    """Every raw view (capture 1) of every finger against the SIRE print of capture
    ``reference_capture`` (the *other* capture) of every finger; group = ``view <v>``."""
    raws = [s for s in samples if s.kind == "contactless"]
    refs = {s.finger: s for s in samples if s.kind == "contact" and s.capture == reference_capture}
    pairs = []
    for v in views:
        for a in (s for s in raws if s.view == v):
            for f in sorted(refs, key=_finger_order):
                if a.capture != reference_capture:
                    pairs.append(Pair(a.key, refs[f].key, a.finger == f, f"view {v}"))
    return pairs


# ----------------------------------------------------------------------------- generating sets
UNSW_SEED = 20261
CL2C_SEED = 20262
FUSION_SEED = 2121   # the three-view set of docs/fusion.md


@dataclass(frozen=True)
class SynthLayout:
    """How a synthetic protocol set is laid out (per finger)."""

    name: str
    views: tuple[str, ...]
    captures: int
    contact: int
    seed: int


UNSW_LAYOUT = SynthLayout("unsw", POSES, captures=2, contact=1, seed=UNSW_SEED)
CL2C_LAYOUT = SynthLayout("cl2c", ("front",), captures=6, contact=6, seed=CL2C_SEED)
FUSION_LAYOUT = SynthLayout("fusion", POSES, captures=1, contact=1, seed=FUSION_SEED)


def _make_finger(index: int, out: str, layout: SynthLayout, config) -> tuple[list[dict], float]:
    """Write finger ``index`` (unless already finished); (manifest rows, CPU s spent here)."""
    import time

    from ..synth import dataset as ds

    rows = ds.finished_rows(out, index)
    if rows is not None:
        return rows, 0.0
    try:
        from ..batch import limit_threads
        limit_threads()
    except ImportError:  # pragma: no cover
        pass
    c0 = time.process_time()
    kwargs = {} if config is None else {"config": config}
    sample = ds.generate_finger(ds.finger_seed(layout.seed, index), views=layout.views,
                                captures=layout.captures, contact=layout.contact, finger=index, **kwargs)
    rows = ds.write_finger(sample, out)
    return rows, time.process_time() - c0


SET_RECORD = "evaluation_set.json"
#: SynthConfig fields added after sets were first recorded: a record without one was made with
#: its default (which leaves the generator's output unchanged)
LATER_SYNTH_FIELDS = ("period_variation", "imaging_profile")   # in the order they were added


def set_record(layout: SynthLayout, synth_config=None) -> dict:
    """What identifies a synthetic protocol set: layout (views, captures, contact prints,
    dataset seed) and the generator config (None = defaults). Stored as ``evaluation_set.json``."""
    import dataclasses

    from ..synth import dataset as ds

    import json

    cfg = synth_config if synth_config is not None else ds.SynthConfig()
    return json.loads(json.dumps({"layout": dataclasses.asdict(layout), "synth_config": repr(cfg)}))


def _same_set(old: dict, want: dict, synth_config=None) -> bool:
    """Whether an existing record ``old`` describes the set ``want`` describes; a record from
    before a field of ``LATER_SYNTH_FIELDS`` existed matches when the config has its default."""
    import dataclasses

    from ..synth import dataset as ds

    if {k: old.get(k) for k in want} == want:
        return True
    cfg = synth_config if synth_config is not None else ds.SynthConfig()
    defaults = ds.SynthConfig()
    if old.get("layout") != want["layout"]:
        return False
    for k in range(1, len(LATER_SYNTH_FIELDS) + 1):     # a record from before the last k fields
        later = LATER_SYNTH_FIELDS[-k:]
        if any(getattr(cfg, f) != getattr(defaults, f) for f in later):
            return False
        legacy = repr(cfg)
        for f in later:
            legacy = legacy.replace(f", {f}={getattr(cfg, f)!r}", "")
        if old.get("synth_config") == legacy:
            return True
    return False


def make_synthetic_set(out: str | os.PathLike, layout: SynthLayout, n_fingers: int, runner=None,
                       synth_config=None) -> list[Sample]:
    """Samples of the first ``n_fingers`` fingers of the synthetic set in ``out``, laid out as
    ``layout``; missing fingers are made with ``finger3d.synth`` (finished ones are kept).

    Finger ``i`` is drawn from ``finger_seed(layout.seed, i)``, so a smaller set is a prefix of
    a larger one and one folder serves every size: ``manifest.csv`` lists every finished finger,
    the returned samples only fingers ``0..n_fingers-1``. ``evaluation_set.json`` records the
    layout, seeds and generator config (a folder made with another one is refused; one without
    the record is adopted) and the CPU seconds each finger took to make (None: not recorded)."""
    import json

    from ..errors import ConfigError
    from ..io import check_writable_dir, write_json_atomic
    from ..synth import dataset as ds

    out = check_writable_dir(out)
    rec_path = out / SET_RECORD
    want = set_record(layout, synth_config)
    record = {**want, "fingers": {}}
    if rec_path.exists():
        old = json.loads(rec_path.read_text())
        if not _same_set(old, want, synth_config):
            raise ConfigError(f"{out} holds a synthetic set made with another layout or generator config "
                              f"({SET_RECORD}); use another folder")
        record["fingers"] = old.get("fingers", {})
    # a folder of fingers without the record (written before it existed) is adopted as is
    idx = list(range(n_fingers))
    if runner is None:
        made = [_make_finger(i, str(out), layout, synth_config) for i in idx]
    else:
        made = runner.map(_make_finger, idx, str(out), layout, synth_config)
    for i, (_, cpu) in zip(idx, made):
        if cpu > 0 or str(i) not in record["fingers"]:
            record["fingers"][str(i)] = {"seed": ds.finger_seed(layout.seed, i),
                                         "cpu_seconds": round(cpu, 2) if cpu > 0 else None}
    rows = [r for rs, _ in made for r in rs]
    k = n_fingers
    while (more := ds.finished_rows(out, k)) is not None:   # fingers a larger run made before
        rows += more
        k += 1
    write_json_atomic(rec_path, record)
    ds.write_manifest(out, rows)
    keep = {str(i) for i in idx}
    return [s for s in load_manifest(out) if s.finger in keep]


def synth_cpu_seconds(out: str | os.PathLike, n_fingers: int) -> tuple[float, int]:
    """(CPU s recorded for making fingers 0..n-1 of a set, how many had a recorded time)."""
    import json

    path = Path(out) / SET_RECORD
    if not path.exists():
        return 0.0, 0
    fingers = json.loads(path.read_text()).get("fingers", {})
    vals = [fingers.get(str(i), {}).get("cpu_seconds") for i in range(n_fingers)]
    vals = [v for v in vals if v]
    return float(sum(vals)), len(vals)


def first_fingers(samples: Sequence[Sample], n: int | None) -> list[Sample]:
    """Samples of the first ``n`` fingers (by finger order); None keeps all."""
    if n is None:
        return list(samples)
    keep = set(_fingers(samples)[:n])
    return [s for s in samples if s.finger in keep]
