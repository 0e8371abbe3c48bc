"""Shared fixtures: seeded synthetic boards rendered once per session."""

from pathlib import Path

import pytest

DATA_DIR = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="session")
def scenario():
    """Render a named synthetic scenario once per session (seed 0)."""
    from calib.synth import make_scenario

    cache = {}

    def get(name, seed=0):
        if (name, seed) not in cache:
            cache[name, seed] = make_scenario(name, seed=seed)
        return cache[name, seed]

    return get


@pytest.fixture(scope="session")
def data_dir():
    """The shared real-photo folder; tests using it skip when it is absent."""
    if not DATA_DIR.is_dir():
        pytest.skip(f"real photo sets not present at {DATA_DIR}")
    return DATA_DIR


def pytest_configure(config):
    """Give child processes a Ctrl-C to react to, however pytest was started.

    A process started in the background of a non-interactive shell (``cmd &``,
    ``nohup``) inherits SIGINT ignored, and so do the ``calib`` processes the
    Ctrl-C tests start, which then never see the SIGINT they are sent.  A
    handler here (not SIG_IGN) makes their SIGINT the default again.
    """
    import signal

    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
