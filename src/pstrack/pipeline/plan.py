"""The pipeline's steps as data: :func:`build_plan` lists, for a run, each step with the
settings its output depends on (``keys``) and the steps whose outputs it reads (``after``),
in the order they run; :func:`gather_results` makes the run's results of theirs.

The list, for label mode ``M`` (``points``, and ``box`` where the training sequences have
gt boxes):

====================  =================================  ===================================
step                  writes                             reads
====================  =================================  ===================================
synth                 ``data/`` (no ``data`` given)      ``synth``
points                ``points/`` (no ``points_dir``)    gt centres of the training frames
pseudo                ``pseudo/``                        the points (TFP)
pseudo_picture        ``pseudo_naive/``, pictures        the points, pseudo
train_M               ``run_M/`` (val_best.pt)           pseudo (points) or gt (box)
refine_roundN         ``pseudo_roundN/``                 the run and pseudo of round N-1
train_points_roundN   ``run_points_roundN/``             pseudo_roundN
associate_M           the association method             the last train_M, validation frames
refit_M               ``run_M_refit/``                   the last train_M's choices
track_M               ``tracks_M/`` (+ scores with gt)   the last train_M / refit_M, choice
export_M              ``export_M/<format>/``             tracks_M
====================  =================================  ===================================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from pstrack.pipeline import steps

METRIC_KEYS = ("HOTA", "DetA", "AssA", "MOTA", "IDF1")
# settings only the steps that link tracks read (they name them in their keys); a step
# recorded with all settings (a self-training round) does not depend on them
LINK_ONLY = ("fill_gaps", "smooth_seconds", "flip_test", "nms_iou", "precision", "association_choice")


@dataclass(frozen=True)
class Step:
    """One step: ``run(pipe, done)`` makes its result (``done``: the results of the steps
    before it, by name); ``keys``: config keys its output depends on (``None``: all);
    ``after``: the steps whose outputs it reads (``None``: all before it); ``data``: whether
    it reads the data (its digest is an input)."""

    name: str
    run: Callable[[Any, dict], Any]
    keys: tuple[str, ...] | None = None
    after: tuple[str, ...] | None = None
    data: bool = True


def build_plan(pipe) -> tuple[list[Step], list[str]]:
    """``(steps, notes)`` of ``pipe``'s run: the steps in order (module doc) and one line
    for each step left out and why."""
    cfg = pipe.cfg
    data = pipe.data_keys()
    plan: list[Step] = []
    notes: list[str] = []
    if cfg.data is None:
        plan.append(Step("synth", lambda p, d: steps.make_data(p), ("synth",), (), data=False))
    if not cfg.points_dir:
        plan.append(Step("points", lambda p, d: steps.make_points(p), data, ("synth",)))
    modes = list(cfg.modes)
    if "box" in modes and not pipe.box_mode_possible:
        modes.remove("box")
        notes.append("[train_box] skipped: box supervision trains on gt boxes, and the training "
                     "sequences have none")
    if "points" in modes:
        plan.append(Step("pseudo", lambda p, d: steps.make_pseudo(p), ("pseudo", *data), ("synth", "points")))
        plan.append(Step("pseudo_picture", lambda p, d: steps.make_pseudo_picture(p), ("pseudo", *data),
                         ("synth", "points", "pseudo")))
    for mode in modes:
        plan += _mode_steps(pipe, mode, data)
    return plan, notes


def _mode_steps(pipe, mode: str, data: tuple[str, ...]) -> list[Step]:
    cfg = pipe.cfg
    train_keys = ("train", "device", "val_every", *data)
    last, labels, run_name = f"train_{mode}", "pseudo", None
    out = [Step(last, lambda p, d, m=mode: steps.train_mode(p, m), train_keys,
                ("synth", "points", "pseudo") if mode == "points" else ("synth",))]
    if mode == "points":
        for r in range(1, cfg.rounds + 1):        # records: all settings, all steps before
            run_name, labels = f"run_points_round{r}", f"pseudo_round{r}"
            out.append(Step(f"refine_round{r}", lambda p, d, r=r: steps.refine_round(p, r)))
            out.append(Step(f"train_points_round{r}", lambda p, d, lab=labels, n=run_name:
                            steps.train_mode(p, "points", lab, n)))
            last = f"train_points_round{r}"
    chosen = None
    if cfg.chooses_associator:                    # on the fitted model, before any refit
        chosen = f"associate_{mode}"
        out.append(Step(chosen, lambda p, d, m=mode, t=last, lab=labels: steps.choose_association(p, m, d[t], lab),
                        ("associators", *LINK_ONLY, *data), ("synth", last)))
    tracked = last
    if cfg.refit:
        tracked = f"refit_{mode}"
        out.append(Step(tracked, lambda p, d, m=mode, t=last, lab=labels, n=run_name:
                        steps.refit_mode(p, m, d[t], lab, n),
                        ("refit", *train_keys), ("synth", "points", "pseudo", last)))
    track_keys = ("eval_sequences", "eval_frames", "association", "render", "device", "split", *LINK_ONLY,
                  *(("associators",) if chosen else ()))
    out.append(Step(f"track_{mode}", lambda p, d, m=mode, t=tracked, f=last, c=chosen:
                    steps.track_and_score(p, m, d[t], d[f], d[c] if c else None),
                    track_keys, ("synth", tracked, last, *((chosen,) if chosen else ()))))
    if cfg.export:
        out.append(Step(f"export_{mode}", lambda p, d, m=mode: steps.export_tracks(p, m), ("export", "split"),
                        (f"track_{mode}",)))
    return out


def gather_results(pipe, done: dict, notes: list[str]) -> dict:
    """The run's results from its steps' (``done``): ``scores`` (label mode -> the track
    step's result), ``pseudo_quality`` (points mode), ``validation`` (label mode -> the
    choices made on the validation frames), ``exports``, ``skipped`` (``notes``) and, with
    both modes scored, their ``ratio``."""
    cfg = pipe.cfg
    modes = [m for m in cfg.modes if f"track_{m}" in done]
    scores = {m: done[f"track_{m}"] for m in modes}
    pseudo = {}
    if "pseudo" in done:
        pseudo = {"tfp": done["pseudo"], "naive": (done.get("pseudo_picture") or {}).get("naive")}
        pseudo.update({f"round{r}": done[f"refine_round{r}"] for r in range(1, cfg.rounds + 1)})
    validation = {}
    for m in modes:
        last = f"train_points_round{cfg.rounds}" if m == "points" and cfg.rounds else f"train_{m}"
        validation[m] = done[last].get("validation")
        if isinstance(done.get(f"associate_{m}"), dict):
            validation[m] = {**(validation[m] or {}), "associator_choice": done[f"associate_{m}"]}
    results = {"scores": scores, "pseudo_quality": pseudo, "validation": validation,
               "exports": {m: done[f"export_{m}"] for m in modes if f"export_{m}" in done}, "skipped": notes}
    if len(scores) == 2 and all(s["combined"] for s in scores.values()):
        results["ratio"] = {k: scores["points"]["combined"][k] / max(scores["box"]["combined"][k], 1e-9)
                            for k in METRIC_KEYS}
    return results
