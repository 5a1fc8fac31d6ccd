from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from backends import PROVIDERS  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared"


@pytest.fixture(scope="session", params=sorted(PROVIDERS))
def chip_url(request: pytest.FixtureRequest):
    """A URL of every backend this machine can reach, for the conformance suite."""
    with PROVIDERS[request.param]() as url:
        yield url


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The shared data folder (Middlebury frames, traffic video) beside the checkout."""
    path = SHARED / "data"
    if not path.is_dir():
        pytest.fail(f"shared data folder missing: {path}")
    return path
