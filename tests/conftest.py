"""Suite-wide fixtures.

``app.cli.main`` configures structlog for the whole process (as a CLI should). Tests that
call it in-process would otherwise leak that configuration (level filter, renderer) into every
later test, e.g. breaking ``structlog.testing.capture_logs`` assertions elsewhere.
"""

from __future__ import annotations

import importlib.abc
import pathlib
import sys

import pytest
import structlog

ROOT = pathlib.Path(__file__).resolve().parent.parent
#: the repository's package directories, importable only as ``powerbot.<name>``
_BARE = {"arcos", "model", "observer", "sim", "control", "experiments", "app"}


class _BareProjectNames(importlib.abc.MetaPathFinder):
    """Refuse ``import control`` & co.: the repository root is on ``sys.path`` (for
    ``benchmarks/``, which is not installed), and without this a test could import a second,
    checkout copy of a package under its bare name and pass while the installed one is broken."""

    def find_spec(self, name, path=None, target=None):
        if name in _BARE:
            raise ModuleNotFoundError(f"import powerbot.{name}, not the checkout's bare "
                                      f"{name!r}", name=name)


sys.meta_path.insert(0, _BareProjectNames())
if str(ROOT) not in sys.path:  # benchmarks/ is a top-level directory, not an installed package
    sys.path.insert(0, str(ROOT))

from .support import close_fds, open_pty  # noqa: E402 - after the finder and sys.path set-up


@pytest.fixture
def pty_pair():
    """(master fd, slave path) of a fresh pty pair; both ends closed afterwards."""
    master, slave, path = open_pty()
    yield master, path
    close_fds(master, slave)


@pytest.fixture(autouse=True)
def _isolate_structlog_config():
    saved = structlog.get_config()
    yield
    structlog.configure(**saved)


# Property tests are deterministic in CI and locally: a fixed derandomized search, so a red
# run is reproducible. Explore more with HYPOTHESIS_PROFILE=explore.
from hypothesis import settings  # noqa: E402 - kept with the profiles it loads

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("explore", max_examples=2000, deadline=None)
import os  # noqa: E402 - kept with the profiles it loads

settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(autouse=True)
def _isolate_data_dirs(tmp_path_factory, monkeypatch):
    """A developer's own ~/.config/powerbot or $POWERBOT_ETC must not change test results:
    every test sees an empty user directory and the shipped data (children inherit this)."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path_factory.mktemp("xdg")))
    monkeypatch.delenv("POWERBOT_ETC", raising=False)
