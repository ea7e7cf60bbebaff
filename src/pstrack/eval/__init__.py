"""Evaluation: HOTA / CLEAR / Identity through TrackEval (:mod:`pstrack.eval.metrics`) and
track-level OSPA (:mod:`pstrack.eval.ospa`)."""

from pstrack.eval.metrics import (
    SUMMARY_KEYS,
    combine_scores,
    evaluate,
    evaluate_sequence,
    format_table,
    score_sequence,
    summarise,
)
from pstrack.eval.ospa import track_ospa

__all__ = ["SUMMARY_KEYS", "combine_scores", "evaluate", "evaluate_sequence", "format_table",
           "score_sequence", "summarise", "track_ospa"]
