"""Shared pytest setup: make ``tests/helpers.py`` importable."""

import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import pytest  # noqa: E402


@pytest.fixture(scope="module")
def one_torch_thread():
    """One intra-op torch thread for a module of tiny tensors (restored after): on a busy
    shared 2-core machine two threads wait on each other, up to 10x slower."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module", autouse=True)
def free_module_temp_dirs(request, tmp_path_factory):
    """Delete the folders a test module made with ``tmp_path_factory`` once the module ends
    without a failure: the training runs of the suite's module fixtures hold 0.2-3 GB each,
    and kept to the session's end they add up to ~8 GB (a full disk failed CI once). A
    module with a failure keeps its folders for a look."""
    base = tmp_path_factory.getbasetemp()
    before = set(base.iterdir())
    failures = request.session.testsfailed
    yield
    if request.session.testsfailed == failures:
        for path in set(base.iterdir()) - before:
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)


@pytest.fixture(scope="session", autouse=True)
def offline_segmenter_by_default(tmp_path_factory):
    """The suite pins the offline segmenter's behaviour: hide pstrack's model folder, so that
    ``segmenter: auto`` runs GrabCut alone in every test (tests of the pretrained backend
    name its model file themselves, tests/test_blazepose.py)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PSTRACK_MODELS", str(tmp_path_factory.mktemp("no_models")))
        yield


# --memory-report: which tests raised the test process's (or its children's) peak memory
def pytest_addoption(parser):
    parser.addoption("--memory-report", action="store_true",
                     help="print the tests that raised the peak resident memory of the test process "
                          "or of a child process, with the new peak (MB)")


_PEAKS: list[tuple[str, str, float]] = []


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if not item.config.getoption("--memory-report"):
        yield
        return
    import resource

    def peaks():
        return (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)

    before = peaks()
    yield
    after = peaks()
    for who, b, a in zip(("process", "child"), before, after):
        if a > b + 100:
            _PEAKS.append((item.nodeid, who, a))


def pytest_terminal_summary(terminalreporter, config):
    if config.getoption("--memory-report"):
        terminalreporter.section("peak memory raised by (MB)")
        for nodeid, who, peak in _PEAKS:
            terminalreporter.write_line(f"{peak:8.0f}  {who:7s}  {nodeid}")
