"""``pstrack fetch-model blazepose``: put the BlazePose model file where pstrack finds it.

Downloads the ``mediapipe==0.10.21`` wheel with ``pip download --no-deps`` into a temporary
folder (removed after; ``--wheel FILE`` uses a wheel already on disk instead), extracts
``pose_landmark_full.tflite`` (BlazePose GHUM full, Google MediaPipe, Apache-2.0), checks its
SHA-256 and writes only that file into ``--out`` (default: pstrack's model folder,
``$PSTRACK_MODELS`` or ``~/.cache/pstrack/models``, where ``pstrack pseudo`` looks for it).
"""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", choices=("blazepose",), help="which model file (blazepose: TFP's person segmenter)")
    p.add_argument("--out", default=None,
                   help="folder to write the file into (default: $PSTRACK_MODELS or ~/.cache/pstrack/models)")
    p.add_argument("--wheel", default=None, help="a mediapipe 0.10.21 wheel on disk (no download)")


def run(args: argparse.Namespace) -> int:
    from pstrack.pseudo.model_files import fetch_blazepose, models_dir

    path = fetch_blazepose(args.out or models_dir(), args.wheel)
    print(f"BlazePose model file (sha256 checked) in {path}")
    return 0
