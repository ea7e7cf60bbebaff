"""Where the BlazePose model file comes from: a path the user gives, an installed mediapipe,
pstrack's model folder, or ``pstrack fetch-model blazepose`` (pip download, extract, checksum).

The file is ``pose_landmark_full.tflite`` (BlazePose GHUM full, Google MediaPipe,
Apache-2.0) as shipped inside the ``mediapipe==0.10.21`` wheel; mediapipe itself need not
be installed (it pins numpy < 2), the one file is enough.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from pstrack.errors import PstrackError

BLAZEPOSE_FILE = "pose_landmark_full.tflite"
BLAZEPOSE_MEMBER = "mediapipe/modules/pose_landmark/" + BLAZEPOSE_FILE
BLAZEPOSE_SHA256 = "e9a5c5cb17f736fafd4c2ec1da3b3d331d6edbe8a0d32395855aeb2cdfd64b9f"
MEDIAPIPE_PIN = "mediapipe==0.10.21"
HOW_TO_GET = ("get it with: pstrack fetch-model blazepose (or give its path with "
              "--segmenter-weights PATH)")


def models_dir() -> Path:
    """pstrack's model folder: ``$PSTRACK_MODELS`` if set, else ``$XDG_CACHE_HOME/pstrack/
    models`` (default ``~/.cache/pstrack/models``). ``pstrack fetch-model`` writes there
    unless given ``--out``."""
    if os.environ.get("PSTRACK_MODELS"):
        return Path(os.environ["PSTRACK_MODELS"])
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "pstrack" / "models"


def mediapipe_model() -> Path | None:
    """The model file inside an installed mediapipe package (not imported), or ``None``."""
    try:
        spec = importlib.util.find_spec("mediapipe")
    except (ImportError, ValueError):
        return None
    for root in (spec.submodule_search_locations or []) if spec else []:
        p = Path(root) / "modules" / "pose_landmark" / BLAZEPOSE_FILE
        if p.is_file():
            return p
    return None


def find_blazepose(path: str | Path | None = None) -> Path | None:
    """The BlazePose model file: ``path`` when given (a file, or a folder holding it),
    else an installed mediapipe's, else the one in :func:`models_dir`; ``None`` when
    there is none. A given path that is not there is not silently replaced."""
    if path:
        p = Path(path)
        p = p / BLAZEPOSE_FILE if p.is_dir() else p
        return p if p.is_file() else None
    found = mediapipe_model()
    if found is not None:
        return found
    p = models_dir() / BLAZEPOSE_FILE
    return p if p.is_file() else None


def require_blazepose(path: str | Path | None = None) -> Path:
    """:func:`find_blazepose` or a :class:`PstrackError` saying in one line how to get it."""
    found = find_blazepose(path)
    if found is None:
        where = f"not found at {path}" if path else "not found (no mediapipe install, none in " \
                                                    f"{models_dir()})"
        raise PstrackError(f"BlazePose model file {BLAZEPOSE_FILE} {where}; {HOW_TO_GET}")
    return found


def blazepose_available(path: str | Path | None = None) -> bool:
    """Whether the BlazePose backend can run here: LiteRT importable and the model file
    found (:func:`find_blazepose`)."""
    if importlib.util.find_spec("ai_edge_litert") is None:
        return False
    return find_blazepose(path) is not None


def sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def extract_blazepose(wheel: str | Path, out: str | Path) -> Path:
    """Copy the model file out of a mediapipe wheel into folder ``out`` (created), checking
    its SHA-256 first; returns the written path. Nothing else is written."""
    wheel = Path(wheel)
    try:
        with zipfile.ZipFile(wheel) as z:
            try:
                data = z.read(BLAZEPOSE_MEMBER)
            except KeyError:
                raise PstrackError(f"{BLAZEPOSE_MEMBER} is not in this wheel (it needs {MEDIAPIPE_PIN})",
                                   wheel) from None
    except zipfile.BadZipFile:
        raise PstrackError("not a wheel (zip) file", wheel) from None
    digest = hashlib.sha256(data).hexdigest()
    if digest != BLAZEPOSE_SHA256:
        raise PstrackError(f"{BLAZEPOSE_FILE} in this wheel has SHA-256 {digest}, not the expected "
                           f"{BLAZEPOSE_SHA256}", wheel)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    target = out / BLAZEPOSE_FILE
    tmp = target.with_name(target.name + ".part")
    tmp.write_bytes(data)
    os.replace(tmp, target)
    return target


def fetch_blazepose(out: str | Path, wheel: str | Path | None = None) -> Path:
    """Write the model file into ``out``: from ``wheel`` (a local mediapipe 0.10.21 wheel)
    when given, else from one ``pip download --no-deps mediapipe==0.10.21`` into a temporary
    folder (removed after). Returns the written path."""
    if wheel is not None:
        return extract_blazepose(wheel, out)
    tmp = tempfile.mkdtemp(prefix="pstrack-fetch-")
    try:
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary=:all:",
               "--dest", tmp, MEDIAPIPE_PIN]
        done = subprocess.run(cmd, capture_output=True, text=True)
        wheels = sorted(Path(tmp).glob("mediapipe-*.whl"))
        if done.returncode != 0 or not wheels:
            last = (done.stderr or done.stdout).strip().splitlines()[-1:] or [""]
            raise PstrackError(f"pip download {MEDIAPIPE_PIN} failed ({last[0]}); download the wheel "
                               "yourself and pass it with --wheel FILE")
        return extract_blazepose(wheels[0], out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
