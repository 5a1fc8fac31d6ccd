from __future__ import annotations

import os
import sys
from collections.abc import Callable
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


#: Small real-data cuts committed with the tests (tests/data/PROVENANCE.md).
FIXTURES = Path(__file__).resolve().parent / "data"
#: The larger real data sets are optional: NEUROFLOW_DATA=DIR, else this folder when present.
DEFAULT_OPTIONAL_DATA = REPO.parent / "shared" / "data"
OPTIONAL_FIXTURE = "optional_data"


def optional_data_root() -> Path | None:
    """`NEUROFLOW_DATA` if set (a folder; empty or missing means none), else the data folder
    beside the checkout when there is one."""
    chosen = os.environ.get("NEUROFLOW_DATA")
    root = Path(chosen).expanduser() if chosen is not None else DEFAULT_OPTIONAL_DATA
    return root if chosen != "" and root.is_dir() and any(root.iterdir()) else None


@pytest.fixture(scope="session")
def fixture_data() -> Path:
    """The committed real-data cuts: a Middlebury pair, a traffic clip, CDnet frames."""
    return FIXTURES


@pytest.fixture(scope="session")
def optional_data() -> Callable[[str], Path]:
    """`find("middlebury/Urban2")`: a path in the optional data sets, or the test is skipped
    with the reason (these sets are not part of a clone)."""
    root = optional_data_root()

    def find(relative: str) -> Path:
        if root is None:
            pytest.skip("optional real data absent (set NEUROFLOW_DATA=DIR; see README, "
                        "'Optional data')")
        path = root / relative
        if not path.exists():
            pytest.skip(f"optional real data {relative} not in {root}")
        return path

    return find


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    # `pytest -m optional_data` runs just the tests that read the optional sets
    for item in items:
        if OPTIONAL_FIXTURE in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.optional_data)
