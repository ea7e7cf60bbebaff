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
