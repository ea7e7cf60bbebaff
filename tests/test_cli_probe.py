"""bench/cli_probe.py (issue 34's probe of the whole command line) on a few of its cases,
in process: the cases still pass, and the probe still tells a wrong result with exit 0 and
a write outside ``--out`` from a right one (so that it cannot rot into passing everything)."""

from __future__ import annotations

import pytest

from helpers import load_bench

pytestmark = pytest.mark.usefixtures("one_torch_thread")

FEW = ["1-seqinfo-name-dotdot-points", "1-cvat-task-name-dotdot", "3-eval-json-inside-tracks",
       "4-ls-x-true", "5-csv-import-off-frame", "6-csv-import-x-inf", "ok-import-csv"]


@pytest.fixture(scope="module")
def probe():
    return load_bench("cli_probe")


def test_a_few_cases_of_the_probe_pass(probe, tmp_path):
    cases = [c for c in probe.CASES if c.name in FEW]
    assert sorted(c.name for c in cases) == sorted(FEW)
    outcomes = probe.probe(cases, tmp_path, in_process=True, echo=lambda line: None)
    assert [(o.case.name, o.verdict) for o in outcomes] == [(c.name, "ok") for c in cases]


def test_the_probe_tells_a_wrong_result_and_a_write_outside_out(probe, tmp_path):
    def points_elsewhere(c):
        return ["points", "--data", c.d, "--out", c.dir / "elsewhere"]      # c.out stays c.dir/out

    cases = [probe.Case("accepted-but-expected-refused", "points", "refuse", lambda c: probe.cmd(c, "points")),
             probe.Case("wrong-check", "points", "accept", lambda c: probe.cmd(c, "points"),
                        check=lambda c, res: "deliberately wrong"),
             probe.Case("writes-outside", "points", "accept", points_elsewhere, check=lambda c, res: None),
             probe.Case("unclear", "import", "refuse",
                        lambda c: probe._import(c, "csv", "c.csv", "frame,id,x,y\n1,1,inf,10\n", "no such words",
                                                extra=["--sequence", probe.SEQ]))]
    verdicts = [o.verdict for o in probe.probe(cases, tmp_path, in_process=True, echo=lambda line: None)]
    assert verdicts[0] == "WRONG RESULT WITH EXIT 0 (accepted)"
    assert verdicts[1] == "WRONG RESULT WITH EXIT 0: deliberately wrong"
    assert verdicts[2].startswith("WRITE OUTSIDE --out") and "elsewhere" in verdicts[2]
    assert verdicts[3] == "UNCLEAR: the line lacks ['no such words']"
    assert probe.summary([]).startswith("# 0 cases")
