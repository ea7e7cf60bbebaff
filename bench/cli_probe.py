"""Probe the whole command line as a careful user would try it (issue 34's classes).

Builds a tiny synthetic dataset (two 64x64 sequences of 6 frames), its points, pseudo boxes,
tracks (the gt boxes written as a tracker's file, and ``pstrack track``'s own) and a model
trained one epoch, then runs each case below as a ``pstrack`` subprocess on a fresh copy
of those inputs. Each case states its outcome up front:

- ``refuse``: exit status 2 and one line on stderr (warnings and argparse's usage aside)
  holding the words the case names: the file at fault and, where a line is at fault, its
  number;
- ``accept``: exit status 0 and a result that the case's check finds right.

Two invariants hold for every case: no file or folder changes outside the case's ``--out``
(the whole work folder is compared before and after, the case's inputs and cwd included;
lock files aside), and no traceback. The script prints one row per case (case, command,
expected, got, verdict) and a summary, and exits 1 when a case gives a wrong result with
exit 0, a traceback, an unclear error (not one line, or not naming the file), refuses a
valid input, or writes outside ``--out``.

Cases that exit 0 by design (their ``note`` says why): ``eval`` scores a tracker's box
lying wholly off the frame as a false positive and warns naming the row (the benchmarks'
toolkits do the same); a ``seqLength`` shorter than the frames found only warns (the
frames are read); ``train`` on a pseudo-box file edited after ``pseudo`` wrote it warns and
trains on the file as it is (a hand correction is a use, not a fault); ``pseudo-eval``
leaves a sequence without a pseudo-box file out and says so.

Usage::

    python bench/cli_probe.py [--work DIR] [--only SUBSTRING ...] [--keep] [--in-process] [--verbose]

``--work``: build everything there (default: a temporary folder, removed afterwards);
``--only``: run only the cases whose name holds one of the substrings; ``--keep``: keep
each case's folder (by default only failed ones are kept, under ``--work``);
``--in-process``: call ``pstrack.cli.main`` in this process instead of a subprocess
(faster, less faithful: the fast test uses it); ``--verbose``: print each refusal's line
under its row; ``--list``: the cases and their expected outcomes. Tiny data, one thread:
about 15 minutes on a shared, loaded 2-core machine, most of it torch's start-up in the
training and tracking cases.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

SEQ = "synth-001"
SIZE = 64                      # frame width and height, pixels
FRAMES = 6
LOCK = ".pstrack.lock"
TRAIN_TINY = ["--epochs", "1", "--input-size", "64x64", "--batch-size", "4", "--threads", "1", "--quiet",
              "--no-augment"]
PSEUDO_FAST = ["--segmenter", "grabcut", "--quiet"]


# -- running pstrack -------------------------------------------------------------------------

@dataclass
class Result:
    rc: int
    out: str
    err: str
    seconds: float

    @property
    def traceback(self) -> bool:
        return "Traceback (most recent call last)" in self.out + self.err


def _src() -> str:
    import pstrack

    return str(Path(pstrack.__file__).resolve().parents[1])


def run_pstrack(args, cwd: Path, in_process: bool = False, timeout: float = 600) -> Result:
    """``pstrack ARGS`` with ``cwd`` as working folder: a subprocess (one torch thread), or
    :func:`pstrack.cli.main` in this process."""
    args = [str(a) for a in args]
    t0 = time.perf_counter()
    if in_process:
        return _in_process(args, cwd, t0)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([_src(), os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONWARNINGS": "default"}
    proc = subprocess.Popen([sys.executable, "-m", "pstrack.cli", *args], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
        rc = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        rc = -9
    return Result(rc, out, err, time.perf_counter() - t0)


def _in_process(args, cwd: Path, t0: float) -> Result:
    from pstrack.cli import main

    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
            warnings.simplefilter("always")
            try:
                rc = main(args)
            except SystemExit as exc:              # argparse
                rc = exc.code if isinstance(exc.code, int) else 2
            except BaseException:                  # noqa: BLE001 - a traceback is what the probe looks for
                traceback.print_exc(file=err)
                rc = 1
    finally:
        os.chdir(here)
    return Result(rc, out.getvalue(), err.getvalue(), time.perf_counter() - t0)


def error_lines(err: str) -> list[str]:
    """stderr's lines less warnings, TFLite's INFO line and argparse's usage block."""
    lines, usage = [], False
    for ln in err.splitlines():
        if not ln.strip() or ln.startswith(("warning:", "INFO:")) or "Warning:" in ln:
            continue
        if ln.startswith("usage:"):
            usage = True
            continue
        if usage and ln.startswith(" "):
            continue
        usage = False
        lines.append(ln)
    return lines


# -- the work folder, snapshots -----------------------------------------------------------------

def snapshot(root: Path) -> dict[str, tuple]:
    """Every file and folder under ``root`` (lock files aside): size, mtime and inode."""
    snap = {}
    for dirpath, _dirs, files in os.walk(root):
        d = Path(dirpath)
        snap[str(d.relative_to(root))] = ("dir",)
        for f in files:
            if f == LOCK:
                continue
            st = os.lstat(d / f)
            snap[str((d / f).relative_to(root))] = (st.st_size, st.st_mtime_ns, st.st_ino)
    return snap


def changed_outside(before: dict, after: dict, root: Path, outs: list[Path]) -> list[str]:
    """Paths that appeared, vanished or changed, other than ``outs``, what lies under them and
    the folders made to hold them."""
    allowed = [str(o.relative_to(root)) for o in outs]
    ancestors = {str(p.relative_to(root)) for o in outs for p in o.parents if root in p.parents or p == root}
    bad = []
    for k in sorted(set(before) | set(after)):
        if before.get(k) == after.get(k):
            continue
        if any(k == a or k.startswith(a + os.sep) for a in allowed):
            continue
        if k in ancestors and after.get(k) == ("dir",):
            continue
        if before.get(k) == ("dir",) and after.get(k) == ("dir",):
            continue
        bad.append(k)
    return bad


@dataclass
class Base:
    """The inputs every case copies: ``data``, ``points``, ``pseudo``, ``tracks`` (gt boxes
    as a tracker's file, unmarked), ``tracked`` and ``run`` (built on demand)."""

    root: Path
    in_process: bool = False

    def pstrack(self, *args, cwd: Path | None = None) -> Result:
        res = run_pstrack(args, cwd or self.root, self.in_process)
        if res.rc != 0:
            raise RuntimeError(f"setup failed: pstrack {' '.join(map(str, args))}\n{res.err[-3000:]}")
        return res

    def build(self, need_run: bool) -> None:
        r = self.root
        if not (r / "data").is_dir():
            self.pstrack("synth", "--out", r / "data", "--seqs", 2, "--length", FRAMES, "--objects", 2,
                         "--width", SIZE, "--height", SIZE, "--seed", 1)
            self.pstrack("points", "--data", r / "data", "--out", r / "points")
            self.pstrack("pseudo", "--data", r / "data", "--points", r / "points", "--out", r / "pseudo",
                         *PSEUDO_FAST)
            (r / "tracks").mkdir()
            for seq in ("synth-001", "synth-002"):
                gt = (r / "data" / seq / "gt" / "gt.txt").read_text().splitlines()
                (r / "tracks" / f"{seq}.txt").write_text("".join(
                    ",".join(row.split(",")[:6] + ["0.9", "-1", "-1", "-1"]) + "\n" for row in gt))
            (r / "tiny.yaml").write_text("model:\n  head_channels: 8\n  embed_dim: 4\n")
        if need_run and not (r / "run" / "model.pt").is_file():
            self.pstrack("train", "--data", r / "data", "--points", r / "points", "--pseudo", r / "pseudo",
                         "--out", r / "run", "--config", r / "tiny.yaml", *TRAIN_TINY)
            self.pstrack("track", "--run", r / "run", "--data", r / "data", "--out", r / "tracked")


class Ctx:
    """One case's folder: copies of the base inputs (``d`` data, ``p`` points, ``ps`` pseudo,
    ``t`` tracks, ``tr`` tracked, ``run`` hard links of the run) and the ``out`` it may
    write (several with :meth:`allow`)."""

    def __init__(self, base: Base, folder: Path):
        self.base, self.dir = base, folder
        for name in ("data", "points", "pseudo", "tracks"):
            shutil.copytree(base.root / name, folder / name)
        self.d, self.p, self.ps, self.t = (folder / n for n in ("data", "points", "pseudo", "tracks"))
        self.out = folder / "out"
        self.outs: list[Path] = []
        self.words: list[str] = []
        self.tiny = base.root / "tiny.yaml"
        self.port = 20000 + os.getpid() % 20000           # annotate: a port no other case holds

    @property
    def run(self) -> Path:
        run = self.dir / "run"
        if not run.exists():
            shutil.copytree(self.base.root / "run", run, copy_function=os.link)
        return run

    @property
    def tr(self) -> Path:
        tr = self.dir / "tracked"
        if not tr.exists():
            shutil.copytree(self.base.root / "tracked", tr)
        return tr

    def want(self, *words) -> None:
        self.words += [str(w) for w in words]

    def allow(self, *paths: Path) -> None:
        self.outs += list(paths)

    def pstrack(self, *args) -> Result:
        return self.base.pstrack(*args, cwd=self.dir)

    def write(self, name: str, text: str) -> Path:
        path = self.dir / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        return path

    def seqinfo(self, key: str, value: str, seq: str = SEQ) -> str:
        """Set ``key=value`` in ``seq``'s seqinfo.ini; returns ``'PATH:LINE'``."""
        ini = self.d / seq / "seqinfo.ini"
        lines = ini.read_text().splitlines()
        k = next(i for i, ln in enumerate(lines) if ln.startswith(f"{key}="))
        lines[k] = f"{key}={value}"
        ini.write_text("\n".join(lines) + "\n")
        return f"{ini}:{k + 1}"

    def row(self, path: Path, row: str, index: int = 0) -> str:
        """Replace line ``index`` (0-based) of ``path`` by ``row``; returns ``'PATH:LINE'``."""
        lines = path.read_text().splitlines()
        lines[index] = row
        path.write_text("\n".join(lines) + "\n")
        return f"{path}:{index + 1}"

    def field(self, path: Path, column: int, value: str, index: int = 0) -> str:
        """Set column ``column`` (0-based) of line ``index`` of ``path``."""
        parts = path.read_text().splitlines()[index].split(",")
        parts[column] = value
        return self.row(path, ",".join(parts), index)

    # the files a case edits
    def gt(self, seq=SEQ) -> Path:
        return self.d / seq / "gt" / "gt.txt"

    def pts(self, seq=SEQ) -> Path:
        return self.p / f"{seq}.txt"

    def pse(self, seq=SEQ) -> Path:
        return self.ps / f"{seq}.txt"

    def trk(self, seq=SEQ) -> Path:
        return self.t / f"{seq}.txt"


# -- the commands --------------------------------------------------------------------------------

def cmd(c: Ctx, name: str, out: Path | None = None) -> list:
    """The argument list of ``name`` on the case's inputs, writing ``out`` (default ``c.out``)."""
    out = out or c.out
    d, p, ps, t = c.d, c.p, c.ps, c.t
    table = {
        "points": lambda: ["points", "--data", d, "--out", out],
        "pseudo": lambda: ["pseudo", "--data", d, "--points", p, "--out", out, *PSEUDO_FAST],
        "propagate": lambda: ["propagate", "--data", d, "--points", p, "--out", out],
        "track": lambda: ["track", "--run", c.run, "--data", d, "--out", out],
        "eval": lambda: ["eval", "--data", d, "--tracks", t, "--json", out / "eval.json"],
        "pseudo-eval": lambda: ["pseudo-eval", "--data", d, "--pseudo", ps, "--json", out / "pe.json"],
        "export-pseudo": lambda: ["export", "--pseudo", ps, "--data", d, "--to", "mot", "--out", out,
                                  "--no-images"],
        "export-tracks": lambda: ["export", "--tracks", t, "--data", d, "--to", "yolo", "--out", out,
                                  "--no-images"],
        "train": lambda: ["train", "--data", d, "--points", p, "--pseudo", ps, "--out", out, "--config", c.tiny,
                          *TRAIN_TINY],
        "train-box": lambda: ["train", "--data", d, "--labels", "box", "--out", out, "--config", c.tiny,
                              *TRAIN_TINY],
        "size-template": lambda: ["size-template", "--data", d, "--pseudo", ps, "--template", out / "t.npz"],
        "show": lambda: ["show", "pseudo", "--data", d, "--pseudo", ps, "--points", p, "--out", out],
        "refine": lambda: ["refine", "--run", c.run, "--data", d, "--points", p, "--pseudo", ps, "--out", out,
                           "--device", "cpu"],
        "annotate": lambda: ["annotate", "--data", d, "--points", p, "--port", str(c.port), "--no-preview"],
        "demo": lambda: ["demo", "--data", d, "--points", p, "--work", out, "--epochs", "1", "--threads", "1"],
    }
    return table[name]()


# -- the cases -----------------------------------------------------------------------------------

@dataclass
class Case:
    name: str
    command: str
    expect: str                                   # "refuse" | "accept"
    setup: Callable[[Ctx], list]                  # edits the case's inputs, returns the argv
    check: Callable[[Ctx, Result], str | None] | None = None   # accept: None when right
    note: str = ""                                # why it exits 0 by design
    run: bool = False                             # needs the trained run
    timeout: float = 600
    klass: str = ""


CASES: list[Case] = []


def case(name, command, expect, setup, check=None, note="", run=False, timeout=600, klass=""):
    CASES.append(Case(name, command, expect, setup, check, note, run, timeout, klass))


def _refuse_name(command: str, kind: str) -> Callable[[Ctx], list]:
    def setup(c: Ctx) -> list:
        value = {"dotdot": "../../X", "abs": str(c.dir / "ABS"), "dot": ".."}[kind]
        c.want(c.seqinfo("name", value), repr(value))
        c.out = c.dir / "a" / "b" / "out"
        if command == "annotate":
            c.out = c.p
        return cmd(c, command)
    return setup


# class 1: a name read from a file never names a path
for _cmd, _kind in [("points", "dotdot"), ("points", "abs"), ("pseudo", "dotdot"), ("pseudo", "abs"),
                    ("propagate", "dot"), ("track", "dotdot"), ("track", "abs"), ("eval", "dotdot"),
                    ("pseudo-eval", "abs"), ("export-pseudo", "dotdot"), ("export-tracks", "abs"),
                    ("train", "dotdot"), ("size-template", "dot"), ("show", "dotdot"), ("refine", "abs"),
                    ("annotate", "dotdot"), ("train-box", "abs")]:
    case(f"1-seqinfo-name-{_kind}-{_cmd}", _cmd, "refuse", _refuse_name(_cmd, _kind),
         run=_cmd in ("track", "refine"), timeout=60 if _cmd == "annotate" else 600, klass="1")


def _csv_seq_name(c: Ctx) -> list:
    f = c.write("clicks.csv", "frame,id,x,y,sequence\n1,1,10,10,../../X\n")
    c.want(f, "../../X")
    return ["import", "--from", "csv", f, "--data", c.d, "--out", c.out]


def _cvat_xml(name: str, tracks: dict, size=(SIZE, SIZE)) -> str:
    """CVAT for video 1.1; tracks: {id: (label, [(cvat frame, x, y)])}."""
    out = ['<?xml version="1.0" encoding="utf-8"?>', "<annotations>", "<version>1.1</version>",
           f"<meta><task><name>{name}</name><size>{FRAMES}</size><mode>interpolation</mode>"
           f"<original_size><width>{size[0]}</width><height>{size[1]}</height></original_size></task></meta>"]
    for tid, (label, rows) in tracks.items():
        out.append(f'<track id="{tid}" label="{label}" source="manual">')
        for f, x, y in rows:
            out.append(f'<points frame="{f}" outside="0" occluded="0" keyframe="1" points="{x},{y}" z_order="0"/>')
        out.append("</track>")
    return "\n".join(out + ["</annotations>"]) + "\n"


def _ls_tasks(clicks, seq=SEQ, image=None) -> list:
    """Label Studio keypoint tasks, one per frame; clicks: [(frame, id, x, y)] in pixels."""
    tasks = []
    for k in sorted({c[0] for c in clicks}):
        result = []
        for f, tid, x, y in clicks:
            if f == k:
                rid = f"r{k}_{tid}"
                result += [{"id": rid, "type": "keypointlabels", "from_name": "kp", "to_name": "image",
                            "original_width": SIZE, "original_height": SIZE,
                            "value": {"x": 100 * x / SIZE, "y": 100 * y / SIZE, "width": 0.6,
                                      "keypointlabels": ["person"]}},
                           {"id": rid, "type": "number", "from_name": "track", "to_name": "image",
                            "value": {"number": tid}}]
        ref = image or f"/data/local-files/?d=mot/{seq}/img1/{k:06d}.jpg"
        tasks.append({"id": 100 + k, "data": {"image": ref}, "annotations": [{"id": k, "result": result}]})
    return tasks


def _import(c: Ctx, fmt: str, name: str, text: str, *words, extra=()) -> list:
    f = c.write(name, text)
    c.want(f, *words)
    return ["import", "--from", fmt, f, "--data", c.d, "--out", c.out, *extra]


def _ls_edit(change, kind="keypointlabels", clicks=((1, 1, 10.0, 10.0),)) -> str:
    tasks = _ls_tasks(list(clicks))
    for r in tasks[0]["annotations"][0]["result"]:
        if r["type"] == kind:
            change(r)
    return json.dumps(tasks)


case("1-csv-sequence-column-dotdot", "import", "refuse", _csv_seq_name, klass="1")
case("1-cvat-task-name-dotdot", "import", "refuse",
     lambda c: _import(c, "cvat-video", "task.xml", _cvat_xml("../../X", {1: ("person", [(0, 10, 10)])})),
     klass="1")
case("1-ls-data-sequence-dotdot", "import", "refuse",
     lambda c: _import(c, "label-studio", "ls.json", json.dumps(
         [{**t, "data": {**t["data"], "sequence": "../../X"}} for t in _ls_tasks([(1, 1, 10, 10)])])), klass="1")
case("1-ls-image-path-dotdot", "import", "refuse",
     lambda c: _import(c, "label-studio", "ls.json", json.dumps(
         _ls_tasks([(1, 1, 10, 10)], image="/data/local-files/?d=../../X/img1/000001.jpg"))), klass="1")


def _classes_with_path_names(c: Ctx) -> list:
    c.write("points/classes.json", json.dumps({SEQ: {"1": "../../evil", "2": "/abs/evil"}}))
    return ["export", "--tracks", c.t, "--data", c.d, "--to", "yolo", "--out", c.out, "--no-images",
            "--classes", c.p / "classes.json"]


def _export_classes_check(c: Ctx, res: Result) -> str | None:
    names = sorted(str(p.relative_to(c.out)) for p in c.out.rglob("*") if p.is_file())
    stray = [n for n in names if "evil" in n]
    return f"a class name became a path: {stray}" if stray else None


case("1-classes-json-names-as-paths-export", "export", "accept", _classes_with_path_names,
     check=_export_classes_check, note="class names are data, written inside the files, never as paths",
     klass="1")


# class 3: an --out that holds another command's outputs
def _into(command: str, folder: Callable[[Ctx], Path], *words) -> Callable[[Ctx], list]:
    def setup(c: Ctx) -> list:
        c.out = folder(c)
        c.want(c.out, *words)
        return cmd(c, command)
    return setup


for _cmd, _what, _folder, _word, _run in [
        ("track", "pseudo", lambda c: c.ps, "pseudo-box folder", True),
        ("pseudo", "tracked", lambda c: c.tr, "tracks folder", True),
        ("pseudo", "run", lambda c: c.run, "training run folder", True),
        ("pseudo", "points", lambda c: c.p, "points folder", False),
        ("points", "run", lambda c: c.run, "training run folder", True),
        ("points", "pseudo", lambda c: c.ps, "pseudo-box folder", False),
        ("train", "its-own-pseudo-input", lambda c: c.ps, "pseudo folder", False),
        ("train", "tracked", lambda c: c.tr, "tracks folder", True),
        ("propagate", "pseudo", lambda c: c.ps, "pseudo-box folder", False),
        ("refine", "its-own-pseudo-input", lambda c: c.ps, "", True),
        ("refine", "tracked", lambda c: c.tr, "tracks folder", True),
        ("show", "its-own-pseudo-input", lambda c: c.ps, "pseudo folder", False),
        ("show", "tracked", lambda c: c.tr, "tracks folder", True),
        ("track", "points", lambda c: c.p, "points folder", True)]:
    case(f"3-{_cmd}-out-into-{_what}-folder", _cmd, "refuse", _into(_cmd, _folder, *[w for w in [_word] if w]),
         run=_run, klass="3")


def _report_into(c: Ctx, target: Callable[[Ctx], Path], command="eval", *words) -> list:
    out = target(c)
    c.out = out
    c.want(out, *words)
    if command == "eval":
        return ["eval", "--data", c.d, "--tracks", c.t, "--json", out]
    if command == "pseudo-eval":
        return ["pseudo-eval", "--data", c.d, "--pseudo", c.ps, "--json", out]
    return ["size-template", "--data", c.d, "--pseudo", c.ps, "--template", out]


for _name, _target, _command in [
        ("eval-json-inside-tracks", lambda c: c.t / "eval.json", "eval"),
        ("eval-json-inside-data", lambda c: c.d / "eval.json", "eval"),
        ("eval-json-on-points-file", lambda c: c.pts(), "eval"),
        ("eval-json-on-pseudo-file", lambda c: c.pse(), "eval"),
        ("eval-json-on-users-notes", lambda c: c.write("notes.txt", "my notes\n"), "eval"),
        ("pseudo-eval-json-on-pseudo-file", lambda c: c.pse(), "pseudo-eval"),
        ("pseudo-eval-json-inside-points", lambda c: c.p / "pe.json", "pseudo-eval"),
        ("size-template-inside-pseudo", lambda c: c.ps / "t.npz", "size-template"),
        ("size-template-on-points-file", lambda c: c.pts(), "size-template"),
        ("size-template-on-users-notes", lambda c: c.write("notes.npz", "not a template\n"), "size-template")]:
    case(f"3-{_name}", _command, "refuse", lambda c, t=_target, k=_command: _report_into(c, t, k), klass="3")


def _other_dataset(c: Ctx) -> tuple[Path, Path]:
    """A second dataset (one sequence 'zzz-001') and a tracks folder for it."""
    other = c.dir / "other"
    c.pstrack("synth", "--out", other, "--seqs", 1, "--length", 4, "--objects", 1, "--width", SIZE,
              "--height", SIZE, "--seed", 9, "--prefix", "zzz")
    tracks = c.dir / "tracks_other"
    tracks.mkdir()
    (tracks / "zzz-001.txt").write_text("1,1,10,10,20,20,0.9,-1,-1,-1\n")
    return other, tracks


def _export_over_earlier(c: Ctx, overwrite: bool) -> list:
    other, tracks = _other_dataset(c)
    c.pstrack("export", "--tracks", tracks, "--data", other, "--to", "yolo", "--out", c.out)
    c.want(c.out, "--overwrite")
    return ["export", "--tracks", c.t, "--data", c.d, "--to", "yolo", "--out", c.out,
            *(["--overwrite"] if overwrite else [])]


def _only_this_export(c: Ctx, res: Result) -> str | None:
    for sub in ("labels", "images"):
        names = sorted(p.name for p in (c.out / sub).iterdir())
        if names != ["synth-001", "synth-002"]:
            return f"{sub}/ holds {names}"
    return None


case("3-export-into-earlier-export", "export", "refuse", lambda c: _export_over_earlier(c, False), klass="3")
case("3-export-overwrite-earlier-export", "export", "accept", lambda c: _export_over_earlier(c, True),
     check=_only_this_export, klass="3")


def _export_overwrite_into(folder: Callable[[Ctx], Path]) -> Callable[[Ctx], list]:
    def setup(c: Ctx) -> list:
        c.out = folder(c)
        c.want(c.out)
        return ["export", "--tracks", c.t, "--data", c.d, "--to", "mot", "--out", c.out, "--overwrite",
                "--no-images"]
    return setup


def _export_into_users_folder(c: Ctx) -> list:
    c.out = c.dir / "mine"
    c.write("mine/notes.txt", "mine\n")
    c.want(c.out, "not empty")
    return ["export", "--tracks", c.t, "--data", c.d, "--to", "mot", "--out", c.out, "--no-images"]


case("3-export-into-users-folder", "export", "refuse", _export_into_users_folder, klass="3")
for _n, _f in [("pseudo", lambda c: c.ps), ("points", lambda c: c.p), ("data", lambda c: c.d),
               ("tracks-input", lambda c: c.t)]:
    case(f"3-export-overwrite-into-{_n}-folder", "export", "refuse", _export_overwrite_into(_f), klass="3")


def _pseudo_edited_then_resumed(c: Ctx) -> list:
    c.pstrack(*cmd(c, "pseudo"))
    victim = c.out / f"{SEQ}.txt"
    c.field(victim, 6, "0.123")
    c.want(victim, "changed after")
    return cmd(c, "pseudo")


def _pseudo_resumed_unchanged(c: Ctx) -> list:
    c.pstrack(*cmd(c, "pseudo"))
    c.saved = {p.name: p.read_bytes() for p in c.out.glob("*.txt")}
    return cmd(c, "pseudo")


def _same_bytes(c: Ctx, res: Result) -> str | None:
    now = {p.name: p.read_bytes() for p in c.out.glob("*.txt")}
    return None if now == c.saved else "the resumed pseudo boxes differ from the first run's"


case("3-pseudo-file-edited-then-resumed", "pseudo", "refuse", _pseudo_edited_then_resumed, klass="3")
case("3-pseudo-resumed-unchanged", "pseudo", "accept", _pseudo_resumed_unchanged, check=_same_bytes, klass="3")


def _pseudo_into_foreign_tracks(c: Ctx) -> list:
    c.out = c.t                                     # a tracker's files (no pstrack mark), same names
    c.want(c.out)
    return cmd(c, "pseudo")


case("3-pseudo-out-onto-another-tools-files", "pseudo", "refuse", _pseudo_into_foreign_tracks, klass="3")


def _checkpoint_swapped(c: Ctx) -> list:
    args = ["train", "--data", c.d, "--points", c.p, "--pseudo", c.ps, "--out", c.out, "--config", c.tiny,
            *TRAIN_TINY, "--seed", "1"]
    c.pstrack(*args)
    (c.out / "checkpoint.pt").unlink()
    os.link(c.run / "checkpoint.pt", c.out / "checkpoint.pt")
    c.want(c.out / "checkpoint.pt", "another run")
    return [*_without(args, "--epochs"), "--epochs", "2", "--resume"]


case("3-train-checkpoint-swapped-then-resumed", "train", "refuse", _checkpoint_swapped, run=True, klass="3")


def _weights_not_a_model(c: Ctx) -> list:
    c.want(c.pse())
    return ["track", "--run", c.run, "--weights", c.pse(), "--data", c.d, "--out", c.out]


case("3-track-weights-not-a-state-dict", "track", "refuse", _weights_not_a_model, run=True, klass="3")
case("3-track-run-is-a-pseudo-folder", "track", "refuse",
     lambda c: (c.want(c.ps), ["track", "--run", c.ps, "--data", c.d, "--out", c.out])[1], klass="3")


def _train_on_edited_pseudo(c: Ctx) -> list:
    c.field(c.pse(), 6, "0.5")
    return cmd(c, "train")


def _warned(word: str, *more: str):
    def check(c: Ctx, res: Result) -> str | None:
        warn = [ln for ln in res.err.splitlines() if "warning" in ln.lower() and word in ln]
        if not warn:
            return f"no warning holding {word!r}"
        missing = [m for m in more if not any(m.format(c=c) in w for w in warn)]
        return f"the warning lacks {missing}" if missing else None
    return check


case("3-train-on-pseudo-edited-after-pseudo", "train", "accept", _train_on_edited_pseudo,
     check=_warned("changed after", "{c.ps}"), klass="3",
     note="a hand-corrected pseudo-box file is trained on as it is, with a warning naming it")


# class 4: import / export never lose or mix labels
def _cvat_dup_ids(c: Ctx) -> list:
    xml = _cvat_xml(SEQ, {1: ("person", [(0, 10, 10)])}) .replace(
        "</annotations>", '<track id="1" label="car" source="manual"><points frame="1" outside="0" '
        'occluded="0" keyframe="1" points="20,20" z_order="0"/></track></annotations>')
    return _import(c, "cvat-video", "dup.xml", xml, 'a second <track id="1">')


case("4-cvat-duplicate-track-ids", "import", "refuse", _cvat_dup_ids, klass="4")


def _second_import(c: Ctx, overwrite=False, same=False) -> list:
    c.out = c.p
    c.first = c.pts().read_text()
    text = "frame,id,x,y,label\n1,1,10,10,person\n2,1,11,10,person\n"
    if same:
        text = "frame,id,x,y\n" + "".join(f"{ln}\n" for ln in c.first.splitlines())
    f = c.write("clicks.csv", text)
    c.want(c.pts(), "--overwrite")
    return ["import", "--from", "csv", f, "--data", c.d, "--sequence", SEQ, "--out", c.p,
            *(["--overwrite"] if overwrite else [])]


def _replaced(c: Ctx, res: Result) -> str | None:
    got = c.pts().read_text()
    if got != "1,1,10.00,10.00\n2,1,11.00,10.00\n":
        return f"points now {got!r}"
    classes = json.loads((c.p / "classes.json").read_text())
    return None if classes.get(SEQ) == {"1": "person"} else f"classes.json {classes}"


def _unchanged_points(c: Ctx, res: Result) -> str | None:
    return None if c.pts().read_text() == c.first else "the points changed"


case("4-second-import-into-points-folder", "import", "refuse", _second_import, klass="4")
case("4-second-import-overwrite", "import", "accept", lambda c: _second_import(c, overwrite=True),
     check=_replaced, klass="4")
case("4-same-import-again", "import", "accept", lambda c: _second_import(c, same=True),
     check=_unchanged_points, note="the same clicks again replace nothing", klass="4")
for _n, _change, _kind, _words in [
        ("x-true", lambda r: r["value"].update(x=True), "keypointlabels", ["'x' True"]),
        ("number-3.7", lambda r: r["value"].update(number=3.7), "number", ["3.7"]),
        ("number-string", lambda r: r["value"].update(number="3"), "number", ["'3'"]),
        ("label-string", lambda r: r["value"].update(keypointlabels="person"), "keypointlabels", ["'person'"]),
        ("original-width-true", lambda r: r.update(original_width=True), "keypointlabels", ["original_width"]),
        ("x-nan-string", lambda r: r["value"].update(x="nan"), "keypointlabels", ["'x'"]),
        ("number-1e400-string", lambda r: r["value"].update(number="1e400"), "number", ["1e400"]),
        ("number-huge", lambda r: r["value"].update(number=10 ** 23), "number", ["1" + "0" * 23])]:
    case(f"4-ls-{_n}", "import", "refuse",
         lambda c, ch=_change, k=_kind, w=_words: _import(c, "label-studio", "ls.json", _ls_edit(ch, k), "task 101",
                                                          *w), klass="4" if "nan" not in _n else "6")
case("4-csv-label-conflict-one-track", "import", "refuse",
     lambda c: _import(c, "csv", "c.csv", "frame,id,x,y,label\n1,1,10,10,person\n2,1,11,10,car\n", "c.csv:3",
                       extra=["--sequence", SEQ]), klass="4")
case("4-cvat-id-1e30", "import", "refuse",
     lambda c: _import(c, "cvat-video", "big.xml", _cvat_xml(SEQ, {10 ** 30: ("person", [(0, 10, 10)])}),
                       "is not an integer"), klass="4")
def _two_files_one_sequence(c: Ctx) -> list:
    a = c.write("a.csv", "frame,id,x,y\n1,1,10,10\n")
    b = c.write("b.csv", "frame,id,x,y\n1,2,20,20\n")
    c.want(b, "labelled twice", a)
    return ["import", "--from", "csv", a, b, "--data", c.d, "--out", c.out, "--sequence", SEQ]


case("4-two-files-one-sequence", "import", "refuse", _two_files_one_sequence, klass="4")


def _roundtrip_classes(c: Ctx) -> list:
    xml = _cvat_xml(SEQ, {1: ("person", [(k, 16, 38) for k in range(FRAMES)]),
                          2: ("car", [(k, 51, 30) for k in range(FRAMES)])})
    f = c.write("two.xml", xml)
    pts, pse = c.dir / "pts", c.dir / "pse"
    c.pstrack("import", "--from", "cvat-video", f, "--data", c.d, "--out", pts)
    c.pstrack("pseudo", "--data", c.d, "--points", pts, "--out", pse, *PSEUDO_FAST)
    return ["export", "--pseudo", pse, "--data", c.d, "--to", "cvat-video", "--out", c.out]


def _labels_kept(c: Ctx, res: Result) -> str | None:
    xml = (c.out / f"{SEQ}.xml").read_text()
    got = sorted(set(re.findall(r'<track id="\d+" label="([^"]+)"', xml)))
    return None if got == ["car", "person"] else f"exported labels {got}"


case("4-cvat-import-pseudo-export-keeps-classes", "export", "accept", _roundtrip_classes, check=_labels_kept,
     klass="4")
case("4-classes-json-wrong-types", "export", "refuse",
     lambda c: (c.write("points/classes.json", json.dumps({SEQ: {"1": 5}})), c.want(c.p / "classes.json"),
                ["export", "--tracks", c.t, "--data", c.d, "--to", "yolo", "--out", c.out, "--no-images",
                 "--classes", c.p / "classes.json"])[-1], klass="4")
case("4-classes-json-not-json", "export", "refuse",
     lambda c: (c.write("points/classes.json", "{'a': 1"), c.want(c.p / "classes.json"),
                ["export", "--tracks", c.t, "--data", c.d, "--to", "coco", "--out", c.out, "--no-images",
                 "--classes", c.p / "classes.json"])[-1], klass="4")


# class 5: values wrong for the frame, in every reader x command that reads it
def _bad(file: Callable[[Ctx], Path], column: int | None, value: str, *words, command: str,
         row: str | None = None) -> Callable[[Ctx], list]:
    def setup(c: Ctx) -> list:
        path = file(c)
        where = c.row(path, row) if row is not None else c.field(path, column, value)
        if command == "annotate":
            c.out = c.p                             # annotate writes the points folder
        if command == "train" and path.parent == c.p:
            # the pseudo boxes were made from the points before the edit: train refuses them
            # by their record, naming the points file
            c.want(c.pse(), "other points", path)
        else:
            c.want(where, *words)
        return cmd(c, command)
    return setup


POINTS, PSEUDO, TRACKS, GT = (lambda c: c.pts()), (lambda c: c.pse()), (lambda c: c.trk()), (lambda c: c.gt())
for _cmd in ("pseudo", "propagate", "train", "show", "refine", "annotate", "demo"):
    case(f"5-points-off-frame-{_cmd}", _cmd, "refuse", _bad(POINTS, 2, "900", "outside", command=_cmd),
         run=_cmd == "refine", timeout=60 if _cmd == "annotate" else 600, klass="5")
for _cmd in ("pseudo", "propagate", "train"):
    case(f"5-points-frame-beyond-seqlength-{_cmd}", _cmd, "refuse", _bad(POINTS, 0, "99", "99", command=_cmd),
         klass="5")
case("5-points-frame-0-propagate", "propagate", "refuse", _bad(POINTS, 0, "0", command="propagate"), klass="5")
for _cmd in ("pseudo", "train", "annotate"):
    case(f"5-points-id-non-integral-{_cmd}", _cmd, "refuse", _bad(POINTS, 1, "1.5", "1.5", command=_cmd),
         timeout=60 if _cmd == "annotate" else 600, klass="5")
for _cmd in ("train", "pseudo-eval", "export-pseudo", "size-template", "show", "refine"):
    case(f"5-pseudo-off-frame-{_cmd}", _cmd, "refuse", _bad(PSEUDO, None, "", "outside", command=_cmd,
                                                            row="1,1,900,900,6,15,0.5,0.5,0.9"),
         run=_cmd == "refine", klass="5")
for _cmd in ("train", "pseudo-eval", "export-pseudo", "show"):
    case(f"5-pseudo-frame-beyond-seqlength-{_cmd}", _cmd, "refuse", _bad(PSEUDO, 0, "99", "99", command=_cmd),
         klass="5")
for _cmd in ("export-pseudo", "train"):
    case(f"5-pseudo-id-non-integral-{_cmd}", _cmd, "refuse", _bad(PSEUDO, 1, "2.5", "2.5", command=_cmd),
         klass="5")
case("5-pseudo-negative-width-export", "export-pseudo", "refuse", _bad(PSEUDO, 4, "-6", command="export-pseudo"),
     klass="5")
case("5-tracks-off-frame-export", "export-tracks", "refuse",
     _bad(TRACKS, None, "", "outside", command="export-tracks", row="1,1,-50,10,20,20,0.9,-1,-1,-1"), klass="5")


def _eval_off_frame(c: Ctx) -> list:
    c.where = c.row(c.trk(), "1,1,-50,10,20,20,0.9,-1,-1,-1")
    return cmd(c, "eval")


def _eval_warned_and_scored(c: Ctx, res: Result) -> str | None:
    if not any(c.where in ln and "outside" in ln for ln in res.err.splitlines()):
        return "no warning naming the row"
    return None if (c.out / "eval.json").is_file() else "no eval.json"


case("5-tracks-off-frame-eval", "eval", "accept", _eval_off_frame, check=_eval_warned_and_scored,
     note="a tracker's box off the frame is a false positive, as the benchmarks' toolkits score it; "
          "warned with its row", klass="5")
for _cmd in ("eval", "export-tracks"):
    case(f"5-tracks-frame-beyond-seqlength-{_cmd}", _cmd, "refuse", _bad(TRACKS, 0, "99", "99", command=_cmd),
         klass="5")
    case(f"5-tracks-id-non-integral-{_cmd}", _cmd, "refuse", _bad(TRACKS, 1, "1.5", "1.5", command=_cmd),
         klass="5")
for _cmd in ("eval", "points", "pseudo-eval", "train-box"):
    case(f"5-gt-frame-beyond-seqlength-{_cmd}", _cmd, "refuse", _bad(GT, 0, "99", "99", command=_cmd), klass="5")
for _cmd in ("eval", "points", "train-box"):
    case(f"5-gt-id-non-integral-{_cmd}", _cmd, "refuse", _bad(GT, 1, "1.5", "1.5", command=_cmd), klass="5")


def _gt_off_frame(command: str) -> Callable[[Ctx], list]:
    def setup(c: Ctx) -> list:
        c.where = c.row(c.gt(), "1,1,900,900,8,16,1,1,1.0")
        return cmd(c, command)
    return setup


def _gt_off_frame_warned(c: Ctx, res: Result) -> str | None:
    if not any(c.where in ln and "wholly outside" in ln for ln in res.err.splitlines()):
        return "no warning naming the gt row"
    points = c.out / f"{SEQ}.txt"
    if points.is_file() and any(r[:2] == ["1", "1"] for r in _rows(points)):
        return "a point was synthesised for a box wholly off the frame"
    return None


for _cmd in ("eval", "points", "train-box"):
    case(f"5-gt-off-frame-{_cmd}", _cmd, "accept", _gt_off_frame(_cmd), check=_gt_off_frame_warned, klass="5",
         note="a gt box wholly off the frame is warned with its row (benchmarks' gt holds such boxes); "
              "no point is synthesised for it")
case("5-csv-import-off-frame", "import", "refuse",
     lambda c: _import(c, "csv", "c.csv", "frame,id,x,y\n1,1,10,10\n2,1,500,10\n", "c.csv:3", "outside",
                       extra=["--sequence", SEQ]), klass="5")
case("5-csv-import-frame-beyond", "import", "refuse",
     lambda c: _import(c, "csv", "c.csv", "frame,id,x,y\n99,1,10,10\n", "c.csv:2", "99", extra=["--sequence", SEQ]),
     klass="5")
case("5-csv-import-id-non-integral", "import", "refuse",
     lambda c: _import(c, "csv", "c.csv", "frame,id,x,y\n1,1.5,10,10\n", "c.csv:2", "id", extra=["--sequence", SEQ]),
     klass="5")
case("5-cvat-import-off-frame", "import", "refuse",
     lambda c: _import(c, "cvat-video", "c.xml", _cvat_xml(SEQ, {1: ("person", [(0, 500, 10)])}), "outside"),
     klass="5")
case("5-cvat-import-frame-offset-beyond", "import", "refuse",
     lambda c: _import(c, "cvat-video", "c.xml", _cvat_xml(SEQ, {1: ("person", [(0, 10, 10)])}), "frame",
                       extra=["--frame-offset", "50"]), klass="5")
case("5-cvat-import-size-differs", "import", "refuse",
     lambda c: _import(c, "cvat-video", "c.xml", _cvat_xml(SEQ, {1: ("person", [(0, 10, 10)])}, (320, 240)),
                       "320x240"), klass="5")
case("5-ls-import-frame-beyond", "import", "refuse",
     lambda c: _import(c, "label-studio", "ls.json", json.dumps(_ls_tasks([(99, 1, 10, 10)])), "99"), klass="5")
case("5-ls-import-off-frame", "import", "refuse",
     lambda c: _import(c, "label-studio", "ls.json", json.dumps(_ls_tasks([(1, 1, 100, 10)])), "outside"),
     klass="5")


def _seqlength_short(c: Ctx) -> list:
    c.seqinfo("seqLength", "4")
    return cmd(c, "points")


def _points_kept_all_frames(c: Ctx, res: Result) -> str | None:
    warn = _warned("seqLength")(c, res)
    if warn:
        return warn
    frames = {int(ln.split(",")[0]) for ln in (c.out / f"{SEQ}.txt").read_text().splitlines()}
    return None if frames == set(range(1, FRAMES + 1)) else f"points on frames {sorted(frames)}"


def _seqinfo_then(key: str, value: str, command: str) -> Callable[[Ctx], list]:
    def setup(c: Ctx) -> list:
        c.seqinfo(key, value)
        return cmd(c, command)
    return setup


case("5-seqinfo-imWidth-128-pseudo", "pseudo", "refuse",
     lambda c: (c.seqinfo("imWidth", "128"), c.want(c.d / SEQ, "seqinfo declares 128x64"), cmd(c, "pseudo"))[2],
     klass="5")
case("5-seqlength-longer-than-frames-pseudo", "pseudo", "accept", _seqinfo_then("seqLength", "10", "pseudo"),
     check=lambda c, res: _warned("seqLength=10")(c, res) or _pseudo_right(c, res), klass="5",
     note="seqLength longer than the frames found warns; the frames found are labelled")
case("5-seqinfo-imHeight-32-eval", "eval", "accept", _seqinfo_then("imHeight", "32", "eval"),
     check=lambda c, res: _eval_perfect(c, res), klass="5",
     note="eval reads no frames: the declared size only serves to check boxes, none here lies wholly off it")
case("5-seqlength-shorter-than-frames-points", "points", "accept", _seqlength_short, check=_points_kept_all_frames,
     note="seqLength shorter than the frames found warns; the frames are read", klass="5")
for _key, _value, _cmd in [("imWidth", "abc", "points"), ("frameRate", "nan", "track"),
                           ("frameRate", "inf", "export-pseudo"), ("seqLength", "-1", "eval"),
                           ("imWidth", "0", "pseudo-eval"), ("seqLength", "6.5", "points")]:
    case(f"5-seqinfo-{_key}-{_value}-{_cmd}", _cmd, "refuse",
         lambda c, k=_key, v=_value, m=_cmd: (c.want(c.seqinfo(k, v), k), cmd(c, m))[1], run=_cmd == "track",
         klass="5" if _value not in ("nan", "inf") else "6")


# class 6: NaN, infinity, the wrong JSON / YAML type
for _file, _col, _value, _cmd in [(POINTS, 2, "nan", "pseudo"), (POINTS, 3, "inf", "propagate"),
                                  (POINTS, 2, "nan", "show"), (TRACKS, 6, "nan", "eval"),
                                  (TRACKS, 2, "inf", "export-tracks"), (GT, 8, "inf", "eval"),
                                  (GT, 2, "nan", "points"), (PSEUDO, 2, "nan", "train"),
                                  (PSEUDO, 6, "inf", "export-pseudo"), (PSEUDO, 4, "nan", "size-template"),
                                  (PSEUDO, 8, "-inf", "pseudo-eval")]:
    _what = {POINTS: "points", TRACKS: "tracks", GT: "gt", PSEUDO: "pseudo"}[_file]
    case(f"6-{_what}-col{_col + 1}-{_value}-{_cmd}", _cmd, "refuse",
         _bad(_file, _col, _value, f"column {_col + 1}", command=_cmd), klass="6")
case("6-csv-import-x-inf", "import", "refuse",
     lambda c: _import(c, "csv", "c.csv", "frame,id,x,y\n1,1,inf,10\n", "c.csv:2", extra=["--sequence", SEQ]),
     klass="6")
case("6-cvat-points-nan", "import", "refuse",
     lambda c: _import(c, "cvat-video", "c.xml", _cvat_xml(SEQ, {1: ("person", [(0, "nan", "nan")])}), "c.xml"),
     klass="6")
case("6-ls-top-level-object", "import", "refuse",
     lambda c: _import(c, "label-studio", "ls.json", json.dumps({"tasks": _ls_tasks([(1, 1, 10, 10)])})),
     klass="6")
case("6-ls-bare-nan-token", "import", "refuse",
     lambda c: _import(c, "label-studio", "ls.json", json.dumps(_ls_tasks([(1, 1, 10, 10)])).replace(
         '"number": 1', '"number": NaN')), klass="6")


def _without(args: list, flag: str) -> list:
    """``args`` less ``flag`` and its value."""
    i = args.index(flag)
    return args[:i] + args[i + 2:]


def _yaml(c: Ctx, text: str, args: list) -> list:
    f = c.write("cfg.yaml", text)
    c.want(f)
    return [*args, "--config", f]


case("6-train-config-lr-inf", "train", "refuse",
     lambda c: _yaml(c, "lr: .inf\n", _without(cmd(c, "train"), "--config")), klass="6")
case("6-pseudo-config-tau-dist-string", "pseudo", "refuse",
     lambda c: _yaml(c, "tau_dist: abc\n", cmd(c, "pseudo")), klass="6")
case("6-propagate-config-tau-nan", "propagate", "refuse",
     lambda c: (_yaml(c, "tau: .nan\n", cmd(c, "propagate")), c.words.clear(), c.want("tau must be > 0"))[0],
     klass="6", note="")
case("6-eval-config-a-list", "eval", "refuse", lambda c: _yaml(c, "- 1\n- 2\n", cmd(c, "eval")), klass="6")
case("6-refine-config-batch-size-string", "refine", "refuse",
     lambda c: _yaml(c, "batch_size: many\n", cmd(c, "refine")), run=True, klass="6")


def _run_config(c: Ctx, extra: str, bad_points: bool = False) -> list:
    if bad_points:
        c.want(c.field(c.pts(), 2, "nan"))
    f = c.write("pipe.yaml", f"data: {c.d}\npoints_dir: {c.p}\nwork: {c.out}\n{extra}")
    if not bad_points:
        c.want(f)
    return ["run", "--config", f]


case("6-run-config-epochs-nan", "run", "refuse", lambda c: _run_config(c, "train:\n  epochs: .nan\n"), klass="6")
case("6-run-points-nan", "run", "refuse", lambda c: _run_config(c, "", bad_points=True), klass="6")
case("6-run-config-unknown-key", "run", "refuse", lambda c: _run_config(c, "epochz: 3\n"), klass="6")
case("6-demo-points-nan", "demo", "refuse", _bad(POINTS, 3, "nan", "column 4", command="demo"), klass="6")


def _annotate_state(c: Ctx) -> list:
    state = c.write(f"points/annotate/{SEQ}.json", '{"frames": NaN')
    c.out = c.p
    c.want(state)
    return cmd(c, "annotate")


case("6-annotate-state-file-malformed", "annotate", "refuse", _annotate_state, timeout=60, klass="6")
for _args, _word in [(["eval", "--ospa-cutoff", "nan"], "OSPA needs cutoff > 0"),
                     (["pseudo", "--tau-dist", "nan"], "tau_dist"),
                     (["train", "--input-size", "65x64"], "input_size"),
                     (["train", "--train-frames", "5-3"], "5-3"),
                     (["train", "--lr", "nan"], "lr must be"),
                     (["track", "--fill-gaps", "-1"], "--fill-gaps"),
                     (["track", "--smooth-seconds", "nan"], "--smooth-seconds"),
                     (["propagate", "--tau", "-1"], "tau must be > 0")]:
    def _flag(c: Ctx, a=_args, w=_word) -> list:
        base = cmd(c, a[0])
        if a[1] in base:                           # replace the probe's own value of the flag
            base = _without(base, a[1])
        c.want(w)
        return [*base, *a[1:]]
    case(f"6-flag{_args[1]}-{_args[2]}", _args[0], "refuse", _flag, run=_args[0] == "track", klass="6")


# accepted runs whose result is checked
def _rows(path: Path) -> list[list[str]]:
    return [ln.split(",") for ln in path.read_text().splitlines() if ln.strip()]


def _points_right(c: Ctx, res: Result) -> str | None:
    for seq in ("synth-001", "synth-002"):
        got = _rows(c.out / f"{seq}.txt")
        want = _rows(c.gt(seq))
        if [r[:2] for r in got] != [r[:2] for r in want]:
            return f"{seq}: points (frame, id) differ from the gt's"
        for g, w in zip(got, want):
            x, y, bw, bh = map(float, w[2:6])
            if abs(float(g[2]) - (x + bw / 2)) > 0.01 or abs(float(g[3]) - (y + bh / 2)) > 0.01:
                return f"{seq}: a point is not its box's centre"
    return None


def _pseudo_right(c: Ctx, res: Result) -> str | None:
    for seq in ("synth-001", "synth-002"):
        got, pts = _rows(c.out / f"{seq}.txt"), _rows(c.pts(seq))
        if [r[:2] for r in got] != [r[:2] for r in pts]:
            return f"{seq}: pseudo rows (frame, id) differ from the points'"
    return None


def _eval_perfect(c: Ctx, res: Result) -> str | None:
    rep = json.loads((c.out / "eval.json").read_text())
    found = []

    def walk(v):
        if isinstance(v, dict):
            for k, x in v.items():
                if k == "HOTA" and isinstance(x, (int, float)):
                    found.append(x)
                walk(x)
        elif isinstance(v, list):
            for x in v:
                walk(x)
    walk(rep)
    if not found:
        return "no HOTA in eval.json"
    return None if min(found) > 0.999 else f"gt scored against itself: HOTA {min(found)}"


def _export_mot_right(c: Ctx, res: Result) -> str | None:
    for seq in ("synth-001", "synth-002"):
        got = [[float(v) for v in r[:6]] for r in _rows(c.out / seq / "gt" / "gt.txt")]
        want = [[float(v) for v in r[:6]] for r in _rows(c.trk(seq))]
        if sorted(got) != sorted(want):
            return f"{seq}: exported boxes differ from the tracks"
    return None


def _import_right(c: Ctx, res: Result) -> str | None:
    got = (c.out / f"{SEQ}.txt").read_text()
    return None if got == "1,1,10.00,12.00\n2,1,11.00,12.50\n" else f"imported {got!r}"


def _propagated(c: Ctx, res: Result) -> str | None:
    frames = {int(r[0]) for r in _rows(c.out / f"{SEQ}.txt")}
    # keyframes 1, 3, 5: the frames between are filled, none after the last keyframe
    return None if frames == set(range(1, FRAMES)) else f"frames {sorted(frames)}"


def _files(*names: str) -> Callable[[Ctx, Result], str | None]:
    def check(c: Ctx, res: Result) -> str | None:
        missing = [n for n in names if not (c.out / n).is_file()]
        return f"missing {missing}" if missing else None
    return check


case("ok-points", "points", "accept", lambda c: cmd(c, "points"), check=_points_right)
case("ok-pseudo", "pseudo", "accept", lambda c: cmd(c, "pseudo"), check=_pseudo_right)
case("ok-eval-gt-as-tracks", "eval", "accept", lambda c: cmd(c, "eval"), check=_eval_perfect)
case("ok-pseudo-eval", "pseudo-eval", "accept", lambda c: cmd(c, "pseudo-eval"), check=_files("pe.json"))
case("ok-export-tracks-mot", "export", "accept",
     lambda c: ["export", "--tracks", c.t, "--data", c.d, "--to", "mot", "--out", c.out, "--no-images"],
     check=_export_mot_right)
for _fmt, _want in [("cvat-video", f"{SEQ}.xml"), ("label-studio", f"{SEQ}.json"),
                    ("coco", "annotations/instances_default.json")]:
    case(f"ok-export-pseudo-{_fmt}", "export", "accept",
         lambda c, f=_fmt: ["export", "--pseudo", c.ps, "--data", c.d, "--to", f, "--out", c.out, "--no-images"]
         if f == "coco" else ["export", "--pseudo", c.ps, "--data", c.d, "--to", f, "--out", c.out],
         check=_files(_want))
case("ok-import-csv", "import", "accept",
     lambda c: ["import", "--from", "csv", c.write("c.csv", "frame,id,x,y\n1,1,10,12\n2,1,11,12.5\n"),
                "--data", c.d, "--sequence", SEQ, "--out", c.out], check=_import_right)
case("ok-propagate-keyframes", "propagate", "accept",
     lambda c: (c.pstrack("points", "--data", c.d, "--out", c.dir / "key", "--every", 2),
                ["propagate", "--data", c.d, "--points", c.dir / "key", "--out", c.out])[1], check=_propagated)
case("ok-size-template", "size-template", "accept", lambda c: cmd(c, "size-template"), check=_files("t.npz"))
case("ok-show-pseudo", "show", "accept", lambda c: cmd(c, "show"),
     check=lambda c, r: None if list(c.out.rglob("*.png")) else "no image drawn")
case("ok-track", "track", "accept", lambda c: cmd(c, "track"), check=_files(f"{SEQ}.txt", "synth-002.txt"),
     run=True)
case("ok-refine", "refine", "accept", lambda c: cmd(c, "refine"), check=_files(f"{SEQ}.txt", "synth-002.txt"),
     run=True)


def _pseudo_eval_missing(c: Ctx) -> list:
    c.pse("synth-002").unlink()
    return cmd(c, "pseudo-eval")


case("5-pseudo-eval-sequence-without-pseudo", "pseudo-eval", "accept", _pseudo_eval_missing,
     check=_warned("left out", "synth-002"), note="a sequence without pseudo boxes is left out, and said so",
     klass="5")


# -- the probe -----------------------------------------------------------------------------------

@dataclass
class Outcome:
    case: Case
    got: str
    verdict: str                 # "ok" or what is wrong
    seconds: float
    detail: str = ""


def judge(cs: Case, c: Ctx, res: Result, outside: list[str]) -> tuple[str, str]:
    """(got, verdict) of one case."""
    lines = error_lines(res.err)
    got = {0: "exit 0", 2: "exit 2", -9: "timeout"}.get(res.rc, f"exit {res.rc}")
    if res.traceback:
        return "traceback", "TRACEBACK"
    if outside:
        return got, f"WRITE OUTSIDE --out: {outside[:4]}"
    if cs.expect == "refuse":
        if res.rc == 0:
            return got, "WRONG RESULT WITH EXIT 0 (accepted)"
        if res.rc == -9 and cs.command == "annotate":
            return "served", "WRONG: served instead of refusing"
        if res.rc != 2:
            return got, f"UNCLEAR: exit {res.rc}"
        if len(lines) != 1:
            return got, f"UNCLEAR: {len(lines)} lines"
        missing = [w for w in c.words if w not in lines[0]]
        return got, (f"UNCLEAR: the line lacks {missing}" if missing else "ok")
    if res.rc != 0:
        return got, "REFUSED A VALID INPUT"
    bad = cs.check(c, res) if cs.check else None
    return got, (f"WRONG RESULT WITH EXIT 0: {bad}" if bad else "ok")


def probe(cases: list[Case], work: Path, in_process: bool = False, keep: bool = False, echo=print,
          verbose: bool = False) -> list[Outcome]:
    base = Base(work / "base", in_process)
    base.root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    base.build(any(cs.run for cs in cases))
    echo(f"# inputs built in {time.perf_counter() - t0:.0f} s under {base.root}")
    outcomes = []
    for k, cs in enumerate(cases):
        folder = work / "cases" / f"{k:03d}-{cs.name}"
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        c = Ctx(base, folder)
        try:
            argv = cs.setup(c)
        except Exception as exc:              # noqa: BLE001 - a setup that fails is the probe's bug
            outcomes.append(Outcome(cs, "setup failed", f"PROBE SETUP FAILED: {exc}", 0.0))
            echo(_row(outcomes[-1]))
            continue
        outs = [c.out, *c.outs]
        before = snapshot(work)
        res = run_pstrack(argv, folder, in_process, cs.timeout)
        after = snapshot(work)
        outside = changed_outside(before, after, work, outs)
        got, verdict = judge(cs, c, res, outside)
        detail = (error_lines(res.err) or [""])[-1][:300] if verdict != "ok" or cs.expect == "refuse" else ""
        if res.traceback:
            detail = res.err.strip().splitlines()[-1][:300]
        o = Outcome(cs, got, verdict, res.seconds, detail)
        outcomes.append(o)
        echo(_row(o, verbose))
        if verdict != "ok" and not in_process:
            (folder / "probe-argv.txt").write_text(" ".join(map(str, argv)) + "\n")
            (folder / "probe-stderr.txt").write_text(res.err)
        elif not keep:
            shutil.rmtree(folder, ignore_errors=True)
    return outcomes


def _row(o: Outcome, verbose: bool = False) -> str:
    mark = "ok" if o.verdict == "ok" else "FAIL"
    line = f"{o.case.name:52s} {o.case.command:13s} {o.case.expect:7s} {o.got:10s} {mark:4s} {o.seconds:5.1f}s"
    if o.verdict != "ok":
        line += f"\n    -> {o.verdict}" + (f"\n    stderr: {o.detail}" if o.detail else "")
    elif verbose and o.detail:
        line += f"\n    {o.detail}"
    return line


def summary(outcomes: list[Outcome]) -> str:
    bad = [o for o in outcomes if o.verdict != "ok"]
    kinds: dict[str, int] = {}
    for o in bad:
        key = o.verdict.split(":")[0]
        kinds[key] = kinds.get(key, 0) + 1
    by_design = [o for o in outcomes if o.case.note and o.got == "exit 0"]
    lines = [f"# {len(outcomes)} cases: {len(outcomes) - len(bad)} ok, {len(bad)} failed"
             + (f" ({', '.join(f'{v} {k}' for k, v in sorted(kinds.items()))})" if bad else ""),
             f"# refused as expected: {sum(o.verdict == 'ok' and o.case.expect == 'refuse' for o in outcomes)}, "
             f"accepted with a right result: {sum(o.verdict == 'ok' and o.case.expect == 'accept' for o in outcomes)}"]
    if by_design:
        lines.append("# exit 0 by design:")
        lines += [f"#   {o.case.name}: {o.case.note}" for o in by_design]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, help="build everything here (default: a temporary folder)")
    ap.add_argument("--only", nargs="*", default=None, help="only the cases whose name holds one of these")
    ap.add_argument("--keep", action="store_true", help="keep every case's folder")
    ap.add_argument("--in-process", action="store_true", help="pstrack.cli.main in this process")
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    ap.add_argument("--verbose", action="store_true", help="print each refusal's line under its row")
    args = ap.parse_args(argv)
    cases = [cs for cs in CASES if args.only is None or any(s in cs.name for s in args.only)]
    if args.list:
        for cs in cases:
            print(f"{cs.name:52s} {cs.command:13s} {cs.expect}" + (f"  (by design: {cs.note})" if cs.note else ""))
        print(f"{len(cases)} cases")
        return 0
    tmp = None
    if args.work is None:
        tmp = tempfile.mkdtemp(prefix="pstrack-probe-")
        work = Path(tmp)
    else:
        work = args.work.resolve()
        work.mkdir(parents=True, exist_ok=True)
    print(f"{'case':52s} {'command':13s} {'expect':7s} {'got':10s} ok")
    try:
        outcomes = probe(cases, work, args.in_process, args.keep, verbose=args.verbose)
    finally:
        if tmp is not None and not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    print(summary(outcomes))
    return 1 if any(o.verdict != "ok" for o in outcomes) else 0


if __name__ == "__main__":
    sys.exit(main())
