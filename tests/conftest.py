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



def _module_fixture_group(item):
    """The module's name if ``item`` uses a module-scoped (or wider) fixture defined in its
    own test module (an expensive set-up such as a rendered figure set or a recorded run),
    else None."""
    info = getattr(item, "_fixtureinfo", None)
    module = getattr(item, "module", None)
    if info is None or module is None:
        return None
    for name in item.fixturenames:
        for fixturedef in info.name2fixturedefs.get(name, ()):
            if (fixturedef.scope in ("module", "package", "session")
                    and getattr(fixturedef.func, "__module__", None) == module.__name__):
                return module.__name__
    return None


def pytest_collection_modifyitems(config, items):
    """Under xdist (``make test`` runs ``-n ... --dist loadgroup``):

    * the tests of a module that share a module-scoped fixture of that module (the wheel's
      venv, the rendered paper figures, the recorded replay log) are one ``xdist_group``, so
      the fixture is set up once, on one worker, not once per worker;
    * the long tests are handed out first (``--no-loadscope-reorder`` keeps this order): the
      groups test files declare (the wheel's, the longest), the module-fixture groups, then
      ``slow`` tests, with the many short tests last to fill in behind them; otherwise a
      long test collected late would run alone on one worker at the end while the others
      sit idle. A stable sort: within each rank the collection order stays.

    Serial runs keep the plain collection order."""
    if not getattr(config.option, "numprocesses", None):
        return
    ranks = {}
    for item in items:
        if item.get_closest_marker("xdist_group") is not None:
            ranks[item.nodeid] = 0             # a group its test file declares (the wheel's)
        elif (group := _module_fixture_group(item)) is not None:
            item.add_marker(pytest.mark.xdist_group(group))
            ranks[item.nodeid] = 1
        else:
            ranks[item.nodeid] = 2 if item.get_closest_marker("slow") is not None else 3
    items.sort(key=lambda item: ranks[item.nodeid])
