import numpy as np
import pytest

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "vpp" / "data" / "examples"
NIST = ROOT.parent / "shared" / "data" / "parts" / "nist"


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """What `vpp plan --robust` keeps (what-if scans) goes to a temporary folder, not ~/.cache."""
    import os

    os.environ["VPP_CACHE"] = str(tmp_path_factory.mktemp("vpp-cache"))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def assert_close(actual, expected, atol=0.0, rtol=0.0, what="value"):
    """Assert element-wise closeness and report the worst element."""
    a, e = np.broadcast_arrays(np.asarray(actual, float), np.asarray(expected, float))
    err = np.abs(a - e)
    tol = atol + rtol * np.abs(e)
    if a.size and not np.all(err <= tol):
        i = np.unravel_index(np.argmax(err - tol), a.shape)
        raise AssertionError(f"{what}: worst element {i}: {a[i]!r} vs {e[i]!r} "
                             f"(|diff| {err[i]:.3g} > tol {tol[i]:.3g}); {np.count_nonzero(err > tol)} of {a.size} off")
