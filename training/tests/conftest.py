import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

SHARED = os.environ.get("SCCN_SHARED", os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "shared"))
SHARED = os.path.abspath(SHARED) if os.path.isdir(SHARED) else "/work/shared"


@pytest.fixture(scope="session")
def shared_dir():
    return SHARED


@pytest.fixture(scope="session")
def tiny_bop(tmp_path_factory):
    """A tiny BOP dataset in the layout of INTERFACES.md, generated with numpy/PIL."""
    from sccn_train.tinybop import make_tiny_bop

    root = tmp_path_factory.mktemp("tiny_bop")
    make_tiny_bop(str(root))
    return str(root)
