"""The whole PS-Track pipeline, step by step, each step resumable.

points -> TFP pseudo boxes -> train (points mode) -> track -> eval, and the same with box
supervision (train on gt boxes) for the reference row. ``pstrack demo`` runs it on a
freshly generated synthetic dataset; ``pstrack run --config YAML`` on any data, your own
clicked footage without gt included (then nothing is scored: the tracks of every frame of
every sequence, their counts, and the exports asked for).

Parts: :mod:`.config` (:class:`PipelineConfig`, the frame-range defaults), :mod:`.cache`
(a cache of finished steps that knows nothing of PS-Track), :mod:`.steps` (the steps as
functions), :mod:`.scoring` (the one place gt is read, where there is gt), :mod:`.plan`
(the declarative list of steps and their inputs), :mod:`.runner` (:class:`Pipeline`: runs
the plan), :mod:`.report` (table and HTML page).

Every step writes into ``work/<step>`` and a marker ``work/steps/<step>.json`` when it
has finished; a rerun skips finished steps (the TFP and training steps also resume
within themselves). Ground truth is read only to synthesise the points, to train the
box-supervised reference and to score, and only where a sequence has it.

Protocol (:mod:`pstrack.data.splits`): the training frames are split into **fit** frames
(the detector trains on them) and **validation** frames (their last 20 % unless
``val_frames`` says otherwise); the scored frames must not overlap the training frames of
the same sequence (refused with an error), and a scored run with no range gets the default
half split (a run without gt trains on the clicked frames and tracks all frames). Every
choice is made on the validation frames: the checkpoint (validation HOTA every
``val_every`` epochs, the best kept) and BYTE's score thresholds (a sweep over
:func:`pstrack.eval.validation.threshold_grid`, saved in ``work/steps/train_<mode>.json``;
every validation is a line of ``run_<mode>/validation.jsonl``). The validation reference
of a label mode is its own labels: gt boxes for the box-supervised run, the TFP pseudo
boxes (made from the points) for the point-supervised run, which so never sees a gt box.
**The scored model is the one fitted on the fit frames** unless ``refit``: then, with
every choice fixed (settings, seed, the chosen epoch and thresholds), the detector is
trained again on fit + validation frames (``run_<mode>_refit/``) and its weights at the
chosen epoch are scored. With ``associators`` other than BYTE alone, the association
method is chosen too: after training, the chosen checkpoint's detections on the
validation frames are linked by each listed method over its own threshold grid
(:func:`pstrack.eval.validation.association_grid`), and the best (validation HOTA; ties:
the first listed) links the scored frames (``work/steps/associate_<mode>.json``). The
scored frames are read only by the ``track_<mode>`` steps, after every choice is fixed.
"""

from __future__ import annotations

from pstrack.pipeline.config import PipelineConfig, pseudo_defaults
from pstrack.pipeline.plan import METRIC_KEYS
from pstrack.pipeline.report import results_table, write_pipeline_report
from pstrack.pipeline.runner import RUN_ONLY, Pipeline

__all__ = ["METRIC_KEYS", "RUN_ONLY", "Pipeline", "PipelineConfig", "pseudo_defaults", "results_table",
           "run_pipeline", "write_pipeline_report"]


def run_pipeline(cfg: PipelineConfig, log=None, overwrite: bool = False, on_step=None) -> dict:
    """Run (or resume) the pipeline of ``cfg``; write ``results.json`` and ``report.html``
    into ``cfg.work`` and return the results (with the report's path under ``report``).
    ``overwrite``: redo the steps made from other settings or inputs instead of stopping.
    ``on_step(name, seconds, skipped)``: called after each step (e.g. a
    :class:`~pstrack.pipeline.eta.StepClock`)."""
    pipe = Pipeline(cfg, log, overwrite, on_step)
    results = pipe.run()
    results["report"] = str(write_pipeline_report(pipe, results))
    return results
