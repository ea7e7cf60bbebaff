"""Ablations of PS-Track on PETS09-S2L1 (issue 6): the paper's Table 7 (a-c), Table S1, S3.

Protocol and detector recipe (``RECIPE``) of bench/pets.py, but 8 epochs validated every 3
(``--epochs``; the budget docs/results.md's ablation rows ran with): training frames 1-397 (fit on
1-317, checkpoint and BYTE thresholds chosen on 318-397; ``--refit``: then retrained on
1-397 with those choices fixed), score on frames 398-795; every row is one
point-supervised pipeline run (:func:`pstrack.pipeline.run_pipeline`) with the same
detector, schedule, resolution and seed, in its own folder ``<work>/runs/<setting>``.
Rows with the same setting (e.g. the full PS-Track row of the components table, sigma = 0
of the noise table and p = 1 of the PEWA table) share one run. Tables:

1. ``components`` (Table 7a): naive pseudo boxes (TFP's negatives and prior off) + L1 loss,
   no PEWA / + TFP / + TFP + UGL / + TFP + UGL + PEWA, and PS-Track with L1 or with
   UGL-Laplace (the same weighting, a Laplace likelihood) in place of UGL;
2. ``noise`` (Table 7b): sigma = 0, 8, 16, 32, 48 px of Gaussian noise on the training points;
3. ``lambda_reg`` (Table 7c): lambda_reg in {1, 2, 3} (and the detector's default);
4. ``pewa_p`` (Table S1): PEWA activation probability p in {0, 0.5, 1} (p = 0: no PEWA);
5. ``pseudo``: pseudo-box quality against gt on frames 1-397 (mean IoU, ...) of the rows
   of tables 1-2;
S3. ``segmenter``: GrabCut beside SAM / SAM2 / SAM3, only for the weights given
   (``--sam-checkpoint``, ``--sam2-checkpoint``, ``--sam3-checkpoint``; SAM3 needs CUDA).

Prints the tables in markdown, writes ``<work>/ablations.md`` and ``<work>/ablations.json``
(every figure comes from a run made here). Rerunning with the same ``--work`` resumes: a
finished row is read back, a partly finished one continues from its last finished step;
a row folder made with other settings (epochs, size, seed, ...) is refused.
``--smoke`` runs everything on a tiny synthetic dataset in about a minute (plumbing only).

Usage::

    .venv/bin/python bench/ablations.py [--work runs/ablations] [--epochs 8] [--only noise]
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pets import RECIPE  # the detector recipe of the headline benchmark

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "PETS09-S2L1"
VAL_EVERY = 3            # epochs between validations, as the 8-epoch recipe docs/results.md's ablation rows ran with
FILL_GAPS = 0            # docs/results.md's ablation rows were linked without gap filling (pstrack.track.interpolate)
WIDTH_SCALE = 1.0        # ... and their pseudo boxes made before TFP's width_scale (default 0.85 since)
PRECISION = "fp32"       # ... and detected in float32 (precision auto, bf16 on CPUs with bf16 units, since)
CHOICE = "argmax"        # ... and BYTE's thresholds taken as validation's argmax (association_choice smoothed since)
SMOOTH = 0.0             # ... and their boxes not smoothed over time (pstrack.track.smoothing)
COPY_PASTE = 0.0         # ... and their detectors trained without copy-paste (RECIPE has it since)
TRAIN_FRAMES, EVAL_FRAMES = "1-397", "398-795"
METRICS = ("HOTA", "DetA", "AssA", "MOTA", "IDF1")

# --smoke: 2 sequences x 10 frames at 128x96, a tiny detector, 1 epoch
SMOKE_SYNTH = {"num_seqs": 2, "num_frames": 10, "num_objects": 3, "width": 128, "height": 96, "seed": 1}
SMOKE_FRAMES = ("1-6", "7-10")
SMOKE_TRAIN = {"epochs": 1, "input_size": [96, 128], "batch_size": 4}
SMOKE_MODEL = {"head_channels": 16, "embed_dim": 8}

TABLES = ("components", "noise", "lambda_reg", "pewa_p", "pseudo", "segmenter")
NOISE_SIGMAS = (0.0, 8.0, 16.0, 32.0, 48.0)
LAMBDAS = (1.0, 2.0, 3.0)
WELL_ABOVE = 2.0        # HOTA points: what "TFP well above naive" is taken to mean
PEWA_PS = (0.0, 0.5, 1.0)
# runs whose config may change between a run and its resumption without changing results
_RUN_ONLY_KEYS = ("progress", "device")
_RUN_ONLY_TRAIN_KEYS = ("threads", "progress")


# ----------------------------------------------------------------------------------------
# Helpers shared with bench/sparse.py
# ----------------------------------------------------------------------------------------
def parse_numbers(text: str, flag: str = "--sigmas") -> list[float]:
    """``'16,0,8'`` -> ``[0.0, 8.0, 16.0]`` (sorted, so a noise table's 0 is its base row);
    ``SystemExit`` naming ``flag`` for anything but a list of numbers >= 0."""
    try:
        vals = sorted({float(v) for v in text.split(",") if v.strip()})
    except ValueError:
        raise SystemExit(f"{flag} must be comma-separated numbers, not {text!r}") from None
    if not vals or vals[0] < 0:
        raise SystemExit(f"{flag} needs values >= 0")
    return vals


def parse_size(text: str) -> list[int]:
    """``'HxW'`` (pixels) -> ``[H, W]``."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SystemExit(f"--input-size must look like 288x384 (H x W), not {text!r}") from None
    return [h, w]


def smoke_data(work: Path) -> Path:
    """The ``--smoke`` dataset (:data:`SMOKE_SYNTH`) in ``<work>/data``, generated once."""
    from pstrack.data.synthetic import generate_dataset

    root = work / "data"
    done = root / ".complete"
    if not done.is_file():
        generate_dataset(root, overwrite=True, **SMOKE_SYNTH)
        done.write_text("generated by bench --smoke\n")
    return root


def protocol(args) -> dict:
    """Data, frame ranges and the shared training settings of one bench invocation."""
    if args.smoke:
        work = Path(args.work)
        data = str(smoke_data(work))
        train = dict(SMOKE_TRAIN)
        model = dict(SMOKE_MODEL)
        frames = SMOKE_FRAMES
    else:
        data = str(Path(args.data))
        train = {**RECIPE, "copy_paste_p": COPY_PASTE, "epochs": args.epochs,
                 "input_size": parse_size(args.input_size), "batch_size": args.batch_size}
        model = {}
        frames = (TRAIN_FRAMES, EVAL_FRAMES)
    train["threads"] = args.threads
    return {"data": data, "train_frames": frames[0], "eval_frames": frames[1], "train": train,
            "model": model, "seed": args.seed, "refit": bool(getattr(args, "refit", False)),
            "val_every": VAL_EVERY}


def _comparable(cfg_dict: dict) -> dict:
    out = {k: v for k, v in cfg_dict.items() if k not in _RUN_ONLY_KEYS and k != "work"}
    out["train"] = {k: v for k, v in (out.get("train") or {}).items() if k not in _RUN_ONLY_TRAIN_KEYS}
    return out


def run_row(cfg, log=print) -> dict:
    """Run (or resume) the pipeline of ``cfg`` (a :class:`~pstrack.pipeline.PipelineConfig`).

    The row's settings are kept in ``<work>/row.json``; resuming a folder made with other
    settings raises :class:`~pstrack.errors.PstrackError` (its finished steps would be
    reused silently otherwise). A second process given the same row waits until the first
    has finished it. Returns the pipeline's results dict."""
    import fcntl

    from pstrack.errors import PstrackError
    from pstrack.pipeline import run_pipeline

    Path(cfg.work).mkdir(parents=True, exist_ok=True)
    # two bench processes may share a row (the full PS-Track row is in four tables): the
    # second waits for the first here and then reads its finished steps back
    with open(Path(cfg.work) / ".row.lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            log(f"another process runs {cfg.work}; waiting for it")
            fcntl.flock(lock, fcntl.LOCK_EX)
        check_row(cfg, claim=True)
        results = run_pipeline(cfg, log=log)
    if "points" not in results["scores"]:
        raise PstrackError("the pipeline gave no points-mode scores", cfg.work)
    return results


def check_row(cfg, claim: bool = False) -> None:
    """Raise :class:`~pstrack.errors.PstrackError` when ``cfg.work`` holds a run made with
    settings other than ``cfg``'s (only run-time keys such as threads may differ); with
    ``claim``, record ``cfg``'s settings there (``<work>/row.json``) when none are yet."""
    from pstrack.config import config_to_dict
    from pstrack.errors import PstrackError
    from pstrack.fsutil import atomic_write_text

    marker = Path(cfg.work) / "row.json"
    if marker.is_file():
        old = json.loads(marker.read_text())
        if _comparable(old) != _comparable(config_to_dict(cfg)):
            raise PstrackError("this row folder holds a run made with other settings (epochs, size, "
                               "seed, data ...); use a new --work or delete the folder", marker)
    elif claim:
        atomic_write_text(marker, json.dumps(config_to_dict(cfg), indent=1))


def data_label(args) -> str:
    """What the tables were measured on, for their header line."""
    if args.smoke:
        return (f"SMOKE TEST (plumbing only): synthetic {SMOKE_SYNTH['num_seqs']} x "
                f"{SMOKE_SYNTH['num_frames']} frames")
    return f"PETS09-S2L1 ({args.data})"


def write_report(work: Path, stem: str, text: str, payload: dict) -> None:
    """Print ``text`` and write it to ``<work>/<stem>.md``, and ``payload`` plus the
    machine's description to ``<work>/<stem>.json`` (both atomically)."""
    from pstrack.fsutil import atomic_write_text

    print("\n" + text)
    atomic_write_text(work / f"{stem}.md", text + "\n")
    atomic_write_text(work / f"{stem}.json",
                      json.dumps({**payload, "machine": machine_info()}, indent=1, default=str))
    print(f"\nwrote {work / (stem + '.md')} and {work / (stem + '.json')}")


def pct(v) -> str:
    """A metric in [0, 1] as a percentage with one decimal ('-' when missing)."""
    return "-" if v is None else f"{100 * v:.1f}"


def markdown(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def machine_info() -> dict:
    """Date, host platform, CPU count and library versions of this run."""
    import torch

    return {"date": datetime.datetime.now().isoformat(timespec="seconds"), "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "torch": torch.__version__,
            "torch_threads": torch.get_num_threads()}


# ----------------------------------------------------------------------------------------
# Settings and rows
# ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Setting:
    """What one ablation run changes against full PS-Track.

    ``tfp``: TFP pseudo boxes (negatives and Kalman prior) or naive ones (point-only
    prompt); ``box_loss``: ``ugl`` | ``ugl-laplace`` | ``l1``; ``pewa_p``: PEWA activation probability
    (0 = no PEWA module at all); ``lambda_reg``: box-loss weight (``None`` = the detector's
    default); ``noise_sigma``: pixels of noise on the training points; ``segmenter`` and
    ``checkpoint``: TFP's promptable segmenter.
    """

    tfp: bool = True
    box_loss: str = "ugl"
    pewa_p: float = 1.0
    lambda_reg: float | None = None
    noise_sigma: float = 0.0
    segmenter: str = "grabcut"
    checkpoint: str | None = None

    def canonical(self) -> Setting:
        """The same setting with ``lambda_reg`` resolved to a number (so that the default
        and its explicit value are one run)."""
        from pstrack.model.detector import DetectorConfig

        lam = DetectorConfig().lambda_reg if self.lambda_reg is None else float(self.lambda_reg)
        return dataclasses.replace(self, lambda_reg=lam, pewa_p=float(self.pewa_p),
                                   noise_sigma=float(self.noise_sigma))

    @property
    def slug(self) -> str:
        """Folder name of the run, e.g. ``tfp-ugl-pewa1-lreg5-noise0-grabcut``."""
        s = self.canonical()
        pewa = f"pewa{s.pewa_p:g}" if s.pewa_p > 0 else "nopewa"
        return "-".join(["tfp" if s.tfp else "naive", s.box_loss, pewa, f"lreg{s.lambda_reg:g}",
                         f"noise{s.noise_sigma:g}", s.segmenter])

    def pipeline_config(self, work: Path, proto: dict, device: str, progress: bool):
        """The :class:`~pstrack.pipeline.PipelineConfig` of this setting (points mode only)."""
        from pstrack.pipeline import PipelineConfig

        s = self.canonical()
        model = {**proto["model"], "box_loss": s.box_loss, "use_pewa": s.pewa_p > 0,
                 "lambda_reg": s.lambda_reg}
        if s.pewa_p > 0:
            model["pewa_p"] = s.pewa_p
        pseudo = {"width_scale": WIDTH_SCALE, **({} if s.tfp else {"negatives": False, "prior": False})}
        if s.segmenter != "grabcut":
            pseudo.update(segmenter=s.segmenter, checkpoint=s.checkpoint, device=device)
        return PipelineConfig(work=str(work / "runs" / self.slug), data=proto["data"],
                              train_frames=proto["train_frames"], eval_frames=proto["eval_frames"],
                              noise_sigma=s.noise_sigma, seed=proto["seed"], pseudo=pseudo,
                              train={**proto["train"], "model": model}, modes=["points"],
                              val_every=proto.get("val_every", VAL_EVERY), refit=proto.get("refit", False),
                              fill_gaps=FILL_GAPS, smooth_seconds=SMOOTH, precision=PRECISION,
                              association_choice=CHOICE, render=False, device=device, progress=progress)


COMPONENTS = (
    ("(1) naive boxes + L1, no PEWA", Setting(tfp=False, box_loss="l1", pewa_p=0.0)),
    ("(2) + TFP", Setting(tfp=True, box_loss="l1", pewa_p=0.0)),
    ("(3) + TFP + UGL", Setting(tfp=True, box_loss="ugl", pewa_p=0.0)),
    ("(4) + TFP + UGL + PEWA (PS-Track)", Setting()),
    ("(5) PS-Track with L1 for UGL", Setting(tfp=True, box_loss="l1", pewa_p=1.0)),
    ("(6) PS-Track with UGL-Laplace for UGL", Setting(tfp=True, box_loss="ugl-laplace", pewa_p=1.0)),
)


def table_rows(args) -> dict[str, list[tuple[str, Setting]]]:
    """Rows (label, setting) of every table, in print order."""
    from pstrack.model.detector import DetectorConfig

    default_lam = DetectorConfig().lambda_reg
    sigmas = parse_numbers(args.sigmas, "--sigmas")
    lams = [(f"{v:g}" + (" (default)" if v == default_lam else ""),
             Setting() if v == default_lam else Setting(lambda_reg=v))
            for v in sorted(set(parse_numbers(args.lambdas, "--lambdas")) | {default_lam})]
    seg = [("grabcut (default)", Setting())]
    if args.sam_checkpoint:
        seg.append(("sam", Setting(segmenter="sam", checkpoint=str(args.sam_checkpoint))))
    if args.sam2_checkpoint:
        seg.append(("sam2", Setting(segmenter="sam2", checkpoint=str(args.sam2_checkpoint))))
    if args.sam3_checkpoint:
        seg.append(("sam3", Setting(segmenter="sam3", checkpoint=str(args.sam3_checkpoint))))
    return {
        "components": list(COMPONENTS),
        "noise": [(f"{s:g}", Setting(noise_sigma=s)) for s in sigmas],
        "lambda_reg": lams,
        "pewa_p": [(f"{p:g}", Setting(pewa_p=p)) for p in PEWA_PS],
        "pseudo": [(f"components {lab}", st) for lab, st in COMPONENTS]
                  + [(f"noise sigma = {s:g} px", Setting(noise_sigma=s)) for s in sigmas],
        "segmenter": seg if len(seg) > 1 else [],
    }


# ----------------------------------------------------------------------------------------
# Tables
# ----------------------------------------------------------------------------------------
TITLES = {
    "components": "Table 1 (paper Table 7a): components",
    "noise": "Table 2 (paper Table 7b): noise on the training points, sigma in px",
    "lambda_reg": "Table 3 (paper Table 7c): box-loss weight lambda_reg",
    "pewa_p": "Table 4 (paper Table S1): PEWA activation probability p (0 = no PEWA)",
    "pseudo": "Table 5: pseudo-box quality against gt on the training frames",
    "segmenter": "Table S3: promptable segmenter",
}
FIRST_COLUMN = {"components": "variant", "noise": "sigma (px)", "lambda_reg": "lambda_reg",
                "pewa_p": "p", "pseudo": "row", "segmenter": "segmenter"}


def row_record(label: str, setting: Setting, outcome: dict) -> dict:
    """One table row for the JSON: label, run folder, metrics, pseudo quality (or error)."""
    rec = {"label": label, "run": setting.slug, "setting": dataclasses.asdict(setting.canonical())}
    if "error" in outcome:
        rec["error"] = outcome["error"]
        return rec
    res = outcome["results"]
    combined = res["scores"]["points"]["combined"]
    rec["metrics"] = {k: combined[k] for k in (*METRICS, "IDSW") if k in combined}
    rec["pseudo_quality"] = res["pseudo_quality"].get("tfp")
    rec["fps"] = res["scores"]["points"]["timing"]["fps"]
    rec["timings"] = res["timings"]
    return rec


def format_table(name: str, records: list[dict]) -> str:
    """Markdown of one table (metrics as percentages)."""
    first = FIRST_COLUMN[name]
    if name in ("pseudo", "segmenter"):
        header = [first, "pseudo mean IoU", "IoU>=0.5", "IoU>=0.7", "Spearman(S_joint, IoU)", "HOTA"]
    else:
        header = [first, *METRICS, "IDSW", "dHOTA"]
    base = next((r for r in records if "metrics" in r), None)
    rows = []
    for r in records:
        if "error" in r:
            rows.append([r["label"], f"failed: {r['error']}"] + [""] * (len(header) - 2))
            continue
        m, q = r["metrics"], r.get("pseudo_quality") or {}
        if name in ("pseudo", "segmenter"):
            rows.append([r["label"], f"{q.get('mean_iou', float('nan')):.3f}",
                         f"{q.get('frac_iou50', float('nan')):.3f}", f"{q.get('frac_iou70', float('nan')):.3f}",
                         f"{q.get('spearman', float('nan')):.3f}", pct(m["HOTA"])])
        else:
            d = 100 * (m["HOTA"] - base["metrics"]["HOTA"])
            rows.append([r["label"], *(pct(m[k]) for k in METRICS), str(int(m.get("IDSW", 0))), f"{d:+.1f}"])
    return markdown(header, rows)


def _hota(records: list[dict], label: str) -> float | None:
    for r in records:
        if r["label"] == label and "metrics" in r:
            return 100 * r["metrics"]["HOTA"]
    return None


def checks(tables: dict[str, list[dict]]) -> list[str]:
    """The issue's expectations against the measured HOTA (points), one line each."""
    out = []

    def line(what, delta, ok, expected):
        out.append(f"{what}: {delta:+.1f} HOTA (expected {expected}) -> {'as expected' if ok else 'NOT as expected'}")

    comp = tables.get("components") or []
    h = [_hota(comp, lab) for lab, _ in COMPONENTS]
    if h[0] is not None and h[1] is not None:
        line("TFP over naive (row 2 - row 1)", h[1] - h[0], h[1] - h[0] >= WELL_ABOVE,
             f"well above 0: at least {WELL_ABOVE:g}")
    if h[1] is not None and h[2] is not None:
        line("UGL (row 3 - row 2)", h[2] - h[1], h[2] >= h[1], ">= 0")
    if h[2] is not None and h[3] is not None:
        line("PEWA (row 4 - row 3)", h[3] - h[2], h[3] >= h[2], ">= 0")
    if h[3] is not None and h[4] is not None:
        line("UGL with PEWA (row 4 - row 5)", h[3] - h[4], h[3] >= h[4], ">= 0")
    noise = tables.get("noise") or []
    h0 = _hota(noise, "0")
    for s, limit in ((8, 1.0), (16, 1.0), (32, 3.0)):
        hs = _hota(noise, f"{s:g}")
        if h0 is not None and hs is not None:
            line(f"noise sigma = {s} px against 0 px", hs - h0, h0 - hs < limit, f"a loss under {limit:g}")
    pe = tables.get("pewa_p") or []
    hp = {p: _hota(pe, f"{p:g}") for p in PEWA_PS}
    if all(v is not None for v in hp.values()):
        best = max(hp, key=lambda p: (hp[p], p))
        out.append(f"PEWA p: best HOTA at p = {best:g} ({hp[best]:.1f}; expected p = 1) -> "
                   f"{'as expected' if hp[1.0] >= max(hp.values()) else 'NOT as expected'}")
    lam = [r for r in tables.get("lambda_reg") or [] if "metrics" in r]
    if lam:
        best = max(lam, key=lambda r: r["metrics"]["HOTA"])
        out.append(f"lambda_reg: best HOTA at {best['label']} ({100 * best['metrics']['HOTA']:.1f}); "
                   f"spread {100 * (best['metrics']['HOTA'] - min(r['metrics']['HOTA'] for r in lam)):.1f} HOTA")
    return out


def _proto_key(proto: dict) -> dict:
    return {**proto, "train": {k: v for k, v in (proto.get("train") or {}).items() if k not in _RUN_ONLY_TRAIN_KEYS}}


def merge_earlier(json_path: Path, proto: dict, records: dict[str, list[dict]]) -> dict[str, list[dict]]:
    """This invocation's tables plus those of an earlier one (``--only``) in the same
    folder with the same protocol, in :data:`TABLES` order; this invocation's win."""
    old = {}
    if json_path.is_file():
        earlier = json.loads(json_path.read_text())
        if _proto_key(earlier.get("protocol") or {}) == _proto_key(json.loads(json.dumps(proto))):
            old = earlier.get("tables", {})
    return {t: records.get(t, old.get(t)) for t in TABLES if t in records or t in old}


# ----------------------------------------------------------------------------------------
# Main
# ----------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA), help="the PETS09-S2L1 sequence folder")
    ap.add_argument("--work", default="runs/ablations", help="output folder (resumable)")
    ap.add_argument("--only", action="append", choices=TABLES,
                    help="run only this table (repeatable); 'pseudo' needs the runs of tables 1-2")
    ap.add_argument("--sigmas", default=",".join(f"{v:g}" for v in NOISE_SIGMAS),
                    help="noise table: point-noise sigmas in px, comma separated (0 is the base row)")
    ap.add_argument("--lambdas", default=",".join(f"{v:g}" for v in LAMBDAS),
                    help="lambda_reg table: box-loss weights, comma separated (the detector's "
                         "default is always a row)")
    ap.add_argument("--sam-checkpoint", help="SAM v1 weights: adds the segmenter table (Table S3)")
    ap.add_argument("--sam2-checkpoint", help="SAM2 weights: adds the segmenter table (Table S3)")
    ap.add_argument("--sam3-checkpoint", help="SAM3 weights (sam3.pt; CUDA): adds the segmenter table (Table S3)")
    add_schedule_arguments(ap, "row")
    return ap


def add_schedule_arguments(ap: argparse.ArgumentParser, unit: str) -> None:
    """The flags every benchmark run shares: schedule, seed, device, threads, --smoke."""
    ap.add_argument("--epochs", type=int, default=8, help=f"training epochs, the same for every {unit}")
    ap.add_argument("--input-size", default="288x384", help="H x W pixels")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0, help="seed of the point noise and of training")
    ap.add_argument("--refit", action="store_true",
                    help="score each row's detector retrained on fit + validation frames with its "
                         "validation choices fixed (as bench/pets.py --refit)")
    ap.add_argument("--device", default="auto", help="auto | cpu | cuda")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch CPU threads (default 1: on a shared 2-core machine two threads stall "
                         "badly whenever another process runs; 0 = torch's default)")
    ap.add_argument("--smoke", action="store_true",
                    help="tiny synthetic dataset, tiny model, 1 epoch: tests the plumbing")


def main(argv=None) -> int:
    import torch

    from pstrack.errors import PstrackError

    args = build_parser().parse_args(argv)
    if not args.smoke and not Path(args.data).is_dir():
        print(f"no PETS09-S2L1 at {args.data}", file=sys.stderr)
        return 2
    if args.threads:
        torch.set_num_threads(args.threads)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    proto = protocol(args)
    wanted = args.only or list(TABLES)
    all_rows = table_rows(args)
    if "segmenter" in wanted and not all_rows["segmenter"] and args.only:
        print("the segmenter table needs --sam-checkpoint, --sam2-checkpoint and/or --sam3-checkpoint",
              file=sys.stderr)
        return 2
    tables = {t: all_rows[t] for t in TABLES if t in wanted and all_rows[t]}
    runs: dict[str, Setting] = {}
    for rows in tables.values():
        for _, st in rows:
            runs.setdefault(st.slug, st)
    cfgs = {slug: st.pipeline_config(work, proto, args.device, progress=not args.smoke)
            for slug, st in runs.items()}
    try:
        for cfg in cfgs.values():
            check_row(cfg)
    except PstrackError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"ablations: {len(runs)} distinct runs for {sum(len(r) for r in tables.values())} rows of "
          f"{len(tables)} table(s) in {work / 'runs'}")
    t0 = time.perf_counter()
    outcomes: dict[str, dict] = {}
    for i, (slug, cfg) in enumerate(cfgs.items(), 1):
        print(f"\n=== run {i}/{len(cfgs)}: {slug}")
        t = time.perf_counter()
        try:
            outcomes[slug] = {"results": run_row(cfg, log=print if not args.smoke else (lambda *a: None))}
        except Exception as exc:  # noqa: BLE001 - keep going: the other rows are still worth having
            traceback.print_exc()
            outcomes[slug] = {"error": f"{type(exc).__name__}: {exc}"}
        print(f"=== {slug}: {time.perf_counter() - t:.0f} s")
    total = time.perf_counter() - t0
    records = {name: [row_record(lab, st, outcomes[st.slug]) for lab, st in rows] for name, rows in tables.items()}
    records = merge_earlier(work / "ablations.json", proto, records)
    head = (f"{data_label(args)}; trained on frames {proto['train_frames']} (points only), scored on frames "
            f"{proto['eval_frames']}; {proto['train']['epochs']} epoch(s) at "
            f"{proto['train']['input_size'][0]}x{proto['train']['input_size'][1]}, batch "
            f"{proto['train']['batch_size']}, seed {args.seed}, BYTE association. Metrics in %; "
            f"dHOTA against the table's first row.")
    parts = [head]
    for name, recs in records.items():
        parts.append(f"### {TITLES[name]}\n\n{format_table(name, recs)}")
    notes = checks(records)
    if notes:
        parts.append("Checks against the paper's expectations:\n" + "\n".join(f"- {n}" for n in notes))
    if "segmenter" not in records:
        parts.append("Table S3 (segmenters) skipped: no --sam-checkpoint / --sam2-checkpoint / "
                     "--sam3-checkpoint given.")
    parts.append(f"This invocation: {total:.0f} s for {len(cfgs)} runs (finished steps of earlier "
                 f"invocations are not counted again).")
    write_report(work, "ablations", "\n\n".join(parts),
                 {"config": vars(args), "protocol": proto, "seconds": total, "tables": records, "checks": notes})
    return 1 if any("error" in o for o in outcomes.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
