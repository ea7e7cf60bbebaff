"""Pseudo-box quality of TFP variants on PETS09-S2L1 (all 795 frames) and TUD-Campus.

    .venv/bin/python bench/pseudo_quality.py [--noise SIGMA] [--frames N]

Points are synthesised from the gt box centres (the paper's protocol; ``--noise`` adds
N(0, sigma^2) pixels per axis). Every variant uses the default offline backend (GrabCut
with its motion cue): naive (no negatives, no prior), +negatives, the paper's causal TFP
and the project's default TFP (offline: Kalman smoother, two passes). Prints mean IoU,
fractions >= 0.5 / >= 0.7, Spearman(score, IoU), ms per object and total seconds, then
the issue's targets for the default. "default, clicks not smoothed" is the default without
its click-noise smoothing (``denoise="off"``; the same boxes as the default on exact
clicks). gt is used only to make points and to score.

Leave one out (``--loo``, issue 13): every setting of :data:`CANDIDATES` is run on the three
groups PETS09-S2L1, TUD-Campus and MOT17-mini (its seven sequences as one group); for each
rotation the setting with the best mean IoU averaged over the two other groups is chosen and
measured on the left-out one (mean IoU, share >= 0.7, Spearman). Results per (setting,
sequence) are cached in ``--work`` so a rerun resumes. A candidate with a size template
(``_template``) uses one fitted on the default TFP boxes (no gt) of the groups that are neither
scored nor left out (:func:`template_sources`), so its figures depend on the rotation.

    .venv/bin/python bench/pseudo_quality.py --loo [--noise SIGMA] [--work DIR] [--candidates 'A;B']

Keyframes (``--keyframes 1,5,10 --noise 8 [--sequence NAME] [--config 'A;B'] [--vary KEY=V1,V2]``): clicks on
every K-th frame of one sequence (default PETS09-S2L1; gt centres + noise), ``propagate``
(kalman) fills the frames between, then TFP with the defaults or the named candidates; the
table gives mean IoU, share >= 0.7, Spearman per K (gt used only to make clicks and to score);
``--vary`` adds a row per value of one TFP setting.

Self-training rounds (``--rounds R0,R1,... [--data ROOT]``, or ``--rounds WORK`` for a pipeline
work folder with ``pseudo/`` and ``pseudo_round<N>/``): each round's pseudo boxes (round 0:
TFP's, then each ``pstrack refine`` output) scored against gt on the frames they cover.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from pstrack.data.groundtruth import read_gt
from pstrack.data.sequence import open_sequence
from pstrack.eval.pseudo_quality import pseudo_quality
from pstrack.labels.points import synthesize_points
from pstrack.pseudo.background import background_model
from pstrack.pseudo.labelling import (
    PseudoConfig,
    gate_background,
    make_segmenter,
    tfp_config,
)
from pstrack.pseudo.tfp import TFP

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
SEQUENCES = ("PETS09-S2L1", "TUD-Campus")
VARIANTS = {
    "naive": dict(prior=False, negatives=False, recentre=False),
    "+negatives": dict(prior=False, recentre=False),
    "causal TFP (paper)": dict(mode="causal", recentre=False),
    "default TFP (offline)": dict(),
    "default, clicks not smoothed": dict(denoise="off"),
}
TARGET_IOU = {"PETS09-S2L1": 0.70, "TUD-Campus": 0.55}

# leave-one-out: groups of sequence folders (dataset roots under DATA) and candidate settings
GROUPS = ("PETS09-S2L1", "TUD-Campus", "MOT17-mini")
# the defaults before issue 13 (every addition of issue 13 off)
OLD_DEFAULT = {"motion_min_clicks": 0.0, "scene_prior": "off", "scene_score": 0.0, "grabcut_motion_gate": 0.0, "size_window": 10,
               "keyframe_denoise": False, "centre_fusion": "mean", "resegment": False, "second_fusion": False,
               "width_scale": 1.0}
CENTRES = {"keyframe_denoise": True, "centre_fusion": "smooth", "resegment": True, "second_fusion": True}
CANDIDATES = {
    "before issue 13": OLD_DEFAULT,
    "scene prior": dict(OLD_DEFAULT, scene_prior="auto", scene_score=0.5),
    "scene prior, no score term": dict(OLD_DEFAULT, scene_prior="auto"),
    "motion gate 0.2": dict(OLD_DEFAULT, grabcut_motion_gate=0.2),
    "motion gate 0.2 + scene": dict(OLD_DEFAULT, grabcut_motion_gate=0.2, scene_prior="auto", scene_score=0.5),
    "default region 0.3 H": dict(OLD_DEFAULT, grabcut_default_height=0.3),
    "default region 0.3 H + scene": dict(OLD_DEFAULT, grabcut_default_height=0.3, scene_prior="auto",
                                         scene_score=0.5),
    "size window 5": dict(OLD_DEFAULT, size_window=5),
    "size window 20": dict(OLD_DEFAULT, size_window=20),
    "size window 20 + scene, no score term": dict(OLD_DEFAULT, size_window=20, scene_prior="auto"),
    "centres smoothed with masks": dict(OLD_DEFAULT, keyframe_denoise=True, centre_fusion="smooth"),
    "centres smoothed with masks, resegment, 2nd fusion": dict(OLD_DEFAULT, **CENTRES),
    "size window 20 + scene + centres": dict(OLD_DEFAULT, size_window=20, scene_prior="auto", **CENTRES),
    "keyframe denoise, mean fusion": dict(OLD_DEFAULT, keyframe_denoise=True),
    "new defaults": dict(OLD_DEFAULT, size_window=20, scene_prior="auto", keyframe_denoise=True),
    "background needs 0.25 of the clicks on motion": dict(OLD_DEFAULT, motion_min_clicks=0.25),
    "background needs 0.5 of the clicks on motion": dict(OLD_DEFAULT, motion_min_clicks=0.5),
    "new defaults + background needs 0.25 of the clicks on motion": dict(
        OLD_DEFAULT, size_window=20, scene_prior="auto", keyframe_denoise=True, motion_min_clicks=0.25),
    "new defaults + centres smoothed, resegment, 2nd fusion": dict(OLD_DEFAULT, size_window=20,
                                                                    scene_prior="auto", **CENTRES),
    # size template (fitted on the default TFP boxes of the groups not scored, see template_sources)
    "defaults + size template, auto": dict(_template=True, size_source="auto"),
    "defaults + size template everywhere": dict(_template=True, size_source="template"),
    "defaults + centres smoothed where the masks follow the scene line": dict(centre_fusion="auto"),
    # box width against the labels' convention (seventh session)
    **{f"defaults + size template, auto, width x{w}": dict(_template=True, size_source="auto", width_scale=w)
       for w in (1.0, 0.95, 0.9, 0.85)},
}
TEMPLATE_FRAMES = 160     # frames per group the template's positives are taken from (evenly spread)


_BACKGROUNDS: dict = {}


def run_tfp(seq, pts, over: dict, template=None):
    """TFP of one sequence with the config ``PseudoConfig(**over)`` (the background, when the
    config uses one, cached per sequence) and an optional size template. Returns the pseudo
    table and the TFP object."""
    cfg = PseudoConfig(**{k: v for k, v in over.items() if not k.startswith("_")})
    key = (str(seq.path), cfg.background_samples, cfg.motion_threshold)
    if cfg.motion == "off":
        bg, threshold = None, None
    else:
        if key not in _BACKGROUNDS:
            _BACKGROUNDS[key] = background_model(seq, cfg.background_samples, cfg.motion_threshold)
        model = _BACKGROUNDS[key]
        bg, threshold = (model.image if model.static else None), model.threshold
    bg, _ = gate_background(cfg, seq.frame, pts, bg, threshold)
    seg = make_segmenter(cfg)
    seg.set_background(bg, threshold)
    tfp = TFP(seg, tfp_config(cfg), template)
    return tfp.run(seq.frame, pts, seq.width, seq.height), tfp


def template_sources(scored: str, held: str, groups=GROUPS) -> tuple[str, ...]:
    """The groups whose pseudo boxes fit the size template used on group ``scored`` in the
    rotation that leaves ``held`` out: the two others when ``scored`` is the left-out group,
    else the third group alone (neither the scored nor the left-out group)."""
    return tuple(g for g in groups if g not in (scored, held))


def group_pseudo(group: str, noise: float, work: Path) -> dict:
    """``{sequence: (sequence, pseudo table)}``: the default TFP's boxes of a group's
    sequences from the synthetic clicks (cached as pseudo files under ``work``; no gt box)."""
    from pstrack.labels.pseudo_boxes import pseudo_path, read_pseudo, write_pseudo

    folder = work / f"default-pseudo-noise{noise:g}" / group
    out = {}
    for seq in group_sequences(group):
        path = pseudo_path(folder, seq.name)
        if not path.is_file():
            gt = read_gt(seq)
            pts = synthesize_points(gt, seq.width, seq.height, noise, np.random.default_rng(0))
            table, _ = run_tfp(seq, pts, {})
            path.parent.mkdir(parents=True, exist_ok=True)
            write_pseudo(path, table)
        out[seq.name] = (seq, read_pseudo(path))
    return out


def group_template(sources: tuple[str, ...], noise: float, work: Path):
    """The size template fitted on the default TFP boxes of the ``sources`` groups (each
    box weighted by its ``S_joint``, at most :data:`TEMPLATE_FRAMES` frames per group), cached
    in ``work``."""
    from pstrack.pseudo.size_template import fit_size_template, load_size_template, pseudo_samples

    path = work / f"template-noise{noise:g}-{'+'.join(sources)}.npz"
    if path.is_file():
        return load_size_template(path)
    samples, aspects = [], []
    for g in sources:
        tables = group_pseudo(g, noise, work)
        got, asp = pseudo_samples([(seq.frame, table) for seq, table in tables.values()], TEMPLATE_FRAMES)
        samples += got
        aspects += asp.tolist()
    t0 = time.perf_counter()
    template = fit_size_template(samples, aspects=np.asarray(aspects))
    template.save(path)
    print(f"size template from {' + '.join(sources)}: {template.n_positives} positives, aspect "
          f"{template.aspect:.3f}, {time.perf_counter() - t0:.0f} s", flush=True)
    return template


def group_sequences(group: str):
    from pstrack.data.sequence import find_sequences

    return find_sequences(DATA / group)


def _figures(q: dict) -> dict:
    return {k: q[k] for k in ("n_gt", "mean_iou", "frac_iou50", "frac_iou70", "spearman")}


def score_group(group: str, label: str, over: dict, noise: float, cache: dict, cache_file: Path,
                sources: tuple[str, ...] = ()) -> dict:
    """Pooled quality of one candidate on one group (cached per sequence in ``cache_file``);
    a candidate with ``_template`` uses the size template fitted on the ``sources`` groups."""
    import json

    from pstrack.eval.pseudo_quality import summarise

    per = {}
    uses = bool(over.get("_template"))
    for seq in group_sequences(group):
        key = json.dumps([label, over, noise, seq.name] + ([list(sources)] if uses else []), sort_keys=True)
        if key not in cache:
            template = group_template(sources, noise, cache_file.parent) if uses else None
            gt = read_gt(seq)
            pts = synthesize_points(gt, seq.width, seq.height, noise, np.random.default_rng(0))
            t0 = time.perf_counter()
            table, tfp = run_tfp(seq, pts, over, template)
            q = pseudo_quality(table, gt)
            cache[key] = {**_figures(q), "iou": q["iou"].tolist(), "score": q["score"].tolist(),
                          "seconds": time.perf_counter() - t0,
                          "scene_used": tfp.scene_used, "size_source": tfp.size_source_used,
                          "scene": tfp.scene.to_dict() if tfp.scene is not None else None}
            cache_file.write_text(json.dumps(cache))
        c = cache[key]
        per[seq.name] = {**c, "n_matched": len(c["iou"]), "n_failed": 0,
                         "iou": np.asarray(c["iou"]), "score": np.asarray(c["score"])}
    return summarise(per)


def leave_one_out(table: dict[tuple, dict], groups=GROUPS, candidates=None) -> list[dict]:
    """Rotations of the leave-one-out protocol from ``{(candidate, group): figures}`` or
    ``{(candidate, group, left-out group): figures}`` (figures that depend on the rotation,
    e.g. a size template fitted on other groups): for each left-out group the candidate with
    the best mean IoU averaged over the other groups (equal weight per group; ties: the first
    candidate), its figures there and on the left-out group, and those of the first candidate
    (the baseline) on the left-out group."""
    candidates = list(candidates or dict.fromkeys(k[0] for k in table))

    def get(c, g, held):
        return table[(c, g, held)] if (c, g, held) in table else table[(c, g)]

    rows = []
    for held in groups:
        train = [g for g in groups if g != held]
        sel = {c: float(np.mean([get(c, g, held)["mean_iou"] for g in train])) for c in candidates}
        best = max(candidates, key=lambda c: (sel[c], -candidates.index(c)))
        rows.append({"left_out": held, "chosen_on": train, "chosen": best, "train_mean_iou": sel[best],
                     "held": get(best, held, held), "baseline": get(candidates[0], held, held)})
    return rows


def main_loo(args) -> int:
    import json

    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    cache_file = work / f"loo-noise{args.noise:g}.json"
    cache = json.loads(cache_file.read_text()) if cache_file.is_file() else {}
    names = [c for c in CANDIDATES if not args.candidates or c in args.candidates.split(";")]
    table = {}
    for c in names:
        over = CANDIDATES[c]
        for g in GROUPS:
            # a template candidate's figures depend on the rotation (which groups fit the template)
            for held in (GROUPS if over.get("_template") else (None,)):
                src = template_sources(g, held or g)
                q = score_group(g, c, over, args.noise, cache, cache_file, src)
                table[(c, g) if held is None else (c, g, held)] = q
                print(f"{c:<30} {g:<12} " + (f"template from {'+'.join(src)}  " if held else "")
                      + f"meanIoU {q['mean_iou']:.3f}  >=0.7 {q['frac_iou70']:.3f}  "
                      f"Spearman {q['spearman']:.3f}", flush=True)

    def left_out_figures(c, g):
        return table[(c, g, g)] if (c, g, g) in table else table[(c, g)]

    print("\n(template candidates: the figures of the group scored with the template fitted on the two others)")
    print("\n| candidate | " + " | ".join(f"{g} mean IoU / >=0.7 / Spearman" for g in GROUPS) + " |")
    print("|---|" + "---|" * len(GROUPS))
    for c in names:
        print(f"| {c} | " + " | ".join(
            f"{left_out_figures(c, g)['mean_iou']:.3f} / {left_out_figures(c, g)['frac_iou70']:.3f} / "
            f"{left_out_figures(c, g)['spearman']:.3f}" for g in GROUPS) + " |")
    rows = leave_one_out(table, GROUPS, names)
    print(f"\nLeave one out (clicks at gt centres + {args.noise:g} px; chosen by mean IoU averaged over "
          "the two other groups):\n")
    print("| left out | chosen on | chosen setting | its mean IoU there | left-out mean IoU | >= 0.7 | "
          f"Spearman | {names[0]}: mean IoU / >= 0.7 / Spearman |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        h, b = r["held"], r["baseline"]
        print(f"| {r['left_out']} | {' + '.join(r['chosen_on'])} | {r['chosen']} | {r['train_mean_iou']:.3f} | "
              f"{h['mean_iou']:.3f} | {h['frac_iou70']:.3f} | {h['spearman']:.3f} | "
              f"{b['mean_iou']:.3f} / {b['frac_iou70']:.3f} / {b['spearman']:.3f} |")
    for r in rows:
        ok = r["held"]["mean_iou"] >= 0.65
        print(f"target {r['left_out']} (left out): mean IoU >= 0.65: {'met' if ok else 'NOT MET'}")
    return 0


def vary_settings(spec: str) -> list[tuple[str, dict]]:
    """``KEY=V1,V2,...`` (a :class:`PseudoConfig` setting and its values, YAML scalars) ->
    ``[(", KEY=V1", {KEY: V1}), ...]``; ``""`` -> ``[("", {})]`` (the setting as the
    candidate has it)."""
    if not spec:
        return [("", {})]
    key, sep, values = spec.partition("=")
    fields = {f.name for f in dataclasses.fields(PseudoConfig)}
    if not sep or key not in fields or not values:
        raise SystemExit(f"--vary wants KEY=V1,V2,... with KEY a PseudoConfig setting, got {spec!r}")
    return [(f", {key}={v}", {key: yaml.safe_load(v)}) for v in values.split(",")]


def main_keyframes(args) -> int:
    """Keyframe clicks on one sequence (all frames), propagated, TFP (see the docstring)."""
    from pstrack.labels.propagate import default_max_gap, propagate_points

    seq = open_sequence(DATA / args.sequence)
    gt = read_gt(seq)
    pts = synthesize_points(gt, seq.width, seq.height, args.noise, np.random.default_rng(0))
    configs = [c for c in args.config.split(";") if c] or [""]
    rows = []
    settings = [((c or "defaults") + suffix, {**(CANDIDATES[c] if c else {}), **changed})
                for c in configs for suffix, changed in vary_settings(args.vary)]
    for name, over in settings:
        for k in [int(v) for v in args.keyframes.split(",")]:
            keys = pts.select((pts.frame - 1) % k == 0)
            prop = propagate_points(keys, "kalman", max_gap=default_max_gap(k),
                                    image_size=(seq.width, seq.height)) if k > 1 else keys
            t0 = time.perf_counter()
            table, tfp = run_tfp(seq, prop, over)
            q = pseudo_quality(table, gt)
            rows.append((name, k, len(keys), q, tfp))
            print(f"{name}: K={k:<3} clicks {len(keys):5d}  meanIoU {q['mean_iou']:.3f}  "
                  f">=0.7 {q['frac_iou70']:.3f}  Spearman {q['spearman']:.3f}  click noise estimated "
                  f"{tfp.click_noise:.1f} px (smoothed: {tfp.denoised})  {time.perf_counter() - t0:.0f} s", flush=True)
    print(f"\n{args.sequence}, all frames, clicks on frames 1, 1+K, ... (gt centres + {args.noise:g} px), "
          "propagate kalman, TFP (a lost point, outside its track's keyframe span, counts IoU 0):\n")
    print("| setting | K | clicks | mean IoU | >= 0.7 | Spearman | click noise estimated (px) |")
    print("|---|---|---|---|---|---|---|")
    for name, k, n, q, tfp in rows:
        print(f"| {name} | {k} | {n} | {q['mean_iou']:.3f} | {q['frac_iou70']:.3f} | {q['spearman']:.3f} | "
              f"{tfp.click_noise:.1f} |")
    return 0


def round_folders(spec: str) -> list[Path]:
    """Pseudo-box folders of the self-training rounds, round 0 first: a comma-separated
    list, or a pipeline work folder (``pseudo/`` then ``pseudo_round1/``, ...)."""
    parts = [Path(p) for p in spec.split(",") if p]
    if len(parts) == 1 and (parts[0] / "pseudo").is_dir():
        work = parts[0]
        rounds = sorted((p for p in work.glob("pseudo_round*") if p.name[12:].isdigit()),
                        key=lambda p: int(p.name[12:]))
        return [work / "pseudo", *rounds]
    return parts


def main_rounds(args) -> int:
    """Quality of each self-training round's pseudo boxes against gt (see the docstring)."""
    from pstrack.data.sequence import find_sequences
    from pstrack.eval.pseudo_quality import summarise
    from pstrack.labels.pseudo_boxes import pseudo_path, read_pseudo

    folders = round_folders(args.rounds)
    missing = [str(p) for p in folders if not p.is_dir()]
    if missing:
        print(f"no such folder: {', '.join(missing)}", file=sys.stderr)
        return 2
    seqs = find_sequences(Path(args.data) if args.data else DATA)
    print("| round | folder | sequences | gt boxes | mean IoU | >= 0.7 | Spearman |")
    print("|---|---|---|---|---|---|---|")
    for r, folder in enumerate(folders):
        per = {}
        for seq in seqs:
            p = pseudo_path(folder, seq.name)
            if not p.is_file():
                continue
            table = read_pseudo(p)
            gt = read_gt(seq)
            per[seq.name] = pseudo_quality(table, gt.select(np.isin(gt.frame, np.unique(table.frame))))
        if not per:
            print(f"| {r} | {folder} | 0 | - | - | - | - |")
            continue
        q = summarise(per)
        print(f"| {r} | {folder} | {len(per)} | {q['n_gt']} | {q['mean_iou']:.3f} | {q['frac_iou70']:.3f} | "
              f"{q['spearman']:.3f} |")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--noise", type=float, default=0.0, help="point noise sigma (pixels)")
    ap.add_argument("--frames", type=int, default=0, help="only the first N frames (0: all)")
    ap.add_argument("--loo", action="store_true", help="the leave-one-out table (issue 13)")
    ap.add_argument("--candidates", default="", help="--loo: only these candidates (';'-separated names)")
    ap.add_argument("--work", default="runs/pseudo-quality", help="--loo: cache folder (resumable)")
    ap.add_argument("--keyframes", default="", help="keyframe spacings K, e.g. 1,5,10 (PETS09-S2L1)")
    ap.add_argument("--config", default="", help="--keyframes: candidate names, ';'-separated (default: the defaults)")
    ap.add_argument("--sequence", default="PETS09-S2L1", help="--keyframes: the sequence folder under the data")
    ap.add_argument("--vary", default="", help="--keyframes: KEY=V1,V2,... one row per value of a TFP setting "
                                                "(e.g. denoise_accel_px=0.25,0.5,1)")
    ap.add_argument("--rounds", default="", help="self-training rounds: pseudo folders 'R0,R1,...' (round 0 = "
                                                  "TFP's) or a pipeline work folder")
    ap.add_argument("--data", default="", help="--rounds: dataset root of the sequences (default: the shared data)")
    args = ap.parse_args(argv)
    if not DATA.is_dir() and not (args.rounds and args.data):
        print(f"no data at {DATA}", file=sys.stderr)
        return 1
    if args.loo:
        return main_loo(args)
    if args.keyframes:
        return main_keyframes(args)
    if args.rounds:
        return main_rounds(args)
    results = {}
    for name in SEQUENCES:
        seq = open_sequence(DATA / name)
        gt = read_gt(seq)
        if args.frames:
            gt = gt.select(gt.frame <= args.frames)
        pts = synthesize_points(gt, seq.width, seq.height, args.noise, np.random.default_rng(0))
        t0 = time.perf_counter()
        base = PseudoConfig()
        model = background_model(seq, base.background_samples, base.motion_threshold)
        bg = model.image if model.static else None
        t_bg = time.perf_counter() - t0
        for label, over in VARIANTS.items():
            cfg = PseudoConfig(**over)
            seg = make_segmenter(cfg)
            seg.set_background(bg, model.threshold)
            t1 = time.perf_counter()
            tfp = TFP(seg, tfp_config(cfg))
            table = tfp.run(seq.frame, pts, seq.width, seq.height)
            dt = time.perf_counter() - t1 + t_bg
            q = pseudo_quality(table, gt)
            q["ms_per_object"] = 1000 * dt / max(len(pts), 1)
            q["seconds"] = dt
            results[(name, label)] = q
            print(f"{name:<12} {label:<22} meanIoU {q['mean_iou']:.3f}  >=0.5 {q['frac_iou50']:.3f}  "
                  f">=0.7 {q['frac_iou70']:.3f}  Spearman {q['spearman']:.3f}  "
                  f"{q['ms_per_object']:.1f} ms/obj  {dt:.1f} s"
                  + (f"  (click noise estimated {tfp.click_noise:.1f} px, smoothed: {tfp.denoised})"
                     if label == "default TFP (offline)" else ""), flush=True)
    print()
    print("| sequence | variant | mean IoU | >=0.5 | >=0.7 | Spearman | ms/object | total s |")
    print("|---|---|---|---|---|---|---|---|")
    for (name, label), q in results.items():
        print(f"| {name} | {label} | {q['mean_iou']:.3f} | {q['frac_iou50']:.3f} | {q['frac_iou70']:.3f} | "
              f"{q['spearman']:.3f} | {q['ms_per_object']:.1f} | {q['seconds']:.1f} |")
    print()
    ok_all = True
    for name in SEQUENCES:
        d, n = results[(name, "default TFP (offline)")], results[(name, "naive")]
        checks = [(f"mean IoU >= {TARGET_IOU[name]:.2f}", d["mean_iou"] >= TARGET_IOU[name]),
                  ("+0.03 over naive", d["mean_iou"] >= n["mean_iou"] + 0.03),
                  ("Spearman >= 0.3", d["spearman"] >= 0.3),
                  ("<= 60 ms per object", d["ms_per_object"] <= 60)]
        for what, ok in checks:
            ok_all &= ok
            print(f"target {name}: {what}: {'met' if ok else 'NOT MET'}")
    return 0 if ok_all else 3


if __name__ == "__main__":
    sys.exit(main())
