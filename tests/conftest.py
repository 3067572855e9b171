"""Suite-wide fixtures.

``control.cli.main`` configures structlog for the whole process (as a CLI should). Tests that
call it in-process would otherwise leak that configuration (level filter, renderer) into every
later test, e.g. breaking ``structlog.testing.capture_logs`` assertions elsewhere.
"""

from __future__ import annotations

import pytest
import structlog


@pytest.fixture(autouse=True)
def _isolate_structlog_config():
    saved = structlog.get_config()
    yield
    structlog.configure(**saved)


# Property tests are deterministic in CI and locally: a fixed derandomized search, so a red
# run is reproducible. Explore more with HYPOTHESIS_PROFILE=explore.
from hypothesis import settings  # noqa: E402

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("explore", max_examples=2000, deadline=None)
import os  # noqa: E402

settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(autouse=True)
def _isolate_data_dirs(tmp_path_factory, monkeypatch):
    """A developer's own ~/.config/powerbot or $POWERBOT_ETC must not change test results:
    every test sees an empty user directory and the shipped data (children inherit this)."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path_factory.mktemp("xdg")))
    monkeypatch.delenv("POWERBOT_ETC", raising=False)
