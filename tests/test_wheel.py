"""The installed wheel works outside the checkout (issue 9): build the wheel, install it into a
fresh venv (dependencies from the package registry), and from a temporary directory run
``--version``, a lockstep run, ``sim`` + ``probe`` and ``report``; python-control (``control``
on PyPI) installs beside it and both import and work.

The slow tests need the package registry (pip; set ``POWERBOT_NO_REGISTRY=1`` to skip them
where there is none); they are the slowest of the suite and are marked ``slow``.
``test_package_data_covers_etc`` is fast and checks pyproject's globs. Under xdist the slow
ones are one ``xdist_group`` (``--dist loadgroup``): one worker builds and installs the wheel once
for the three of them.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import tomllib
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
PIP_TIMEOUT_S = 900


def test_package_data_covers_etc() -> None:
    """Every file people edit in etc/ is matched by a package-data glob (so it is shipped)."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert cfg["package-dir"]["powerbot.etc"] == "etc"
    globs = cfg["package-data"]["powerbot.etc"]
    matched = {p for g in globs for p in (ROOT / "etc").glob(g)}
    files = {p for p in (ROOT / "etc").rglob("*") if p.is_file() and p.suffix != ".pyc"
             and "__pycache__" not in p.parts and p.name != "__init__.py"}
    assert files and files <= matched, sorted(str(p) for p in files - matched)


def _run(argv: list[str], *, cwd: pathlib.Path, env: dict[str, str],
         timeout: float = 300) -> subprocess.CompletedProcess[str]:
    p = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, f"{argv}: rc {p.returncode}\n{p.stdout}\n{p.stderr}"
    return p


class Venv:
    def __init__(self, root: pathlib.Path, wheel: pathlib.Path) -> None:
        self.root, self.wheel = root, wheel
        self.bin = root / "venv" / "bin"
        self.work = root / "work"  # outside the checkout: nothing of the repository is near
        self.work.mkdir()
        # no PYTHONPATH, no POWERBOT_ETC: only what the wheel installed
        self.env = {k: v for k, v in os.environ.items()
                    if k not in ("PYTHONPATH", "POWERBOT_ETC", "VIRTUAL_ENV")}
        self.env["PATH"] = f"{self.bin}{os.pathsep}{self.env.get('PATH', '')}"
        self.env["XDG_CONFIG_HOME"] = str(root / "xdg")

    def python(self, *args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
        return _run([str(self.bin / "python"), *args], cwd=self.work, env=self.env,
                    timeout=timeout)

    def powerbot(self, *args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
        return _run([str(self.bin / "powerbot"), *args], cwd=self.work, env=self.env,
                    timeout=timeout)

    def site_packages(self) -> pathlib.Path:
        out = self.python("-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])")
        return pathlib.Path(out.stdout.strip())


@pytest.fixture(scope="module")
def venv(tmp_path_factory: pytest.TempPathFactory) -> Venv:
    if os.environ.get("POWERBOT_NO_REGISTRY"):
        pytest.skip("POWERBOT_NO_REGISTRY is set: no package registry to install from")
    root = tmp_path_factory.mktemp("wheel")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(root / "dist"),
          str(ROOT)], cwd=root, env=env, timeout=PIP_TIMEOUT_S)
    (wheel,) = (root / "dist").glob("powerbot-*.whl")
    _run([sys.executable, "-m", "venv", str(root / "venv")], cwd=root, env=env)
    v = Venv(root, wheel)
    v.python("-m", "pip", "install", "-q", f"{wheel}[report]", timeout=PIP_TIMEOUT_S)
    return v


@pytest.mark.slow
@pytest.mark.xdist_group("wheel")
def test_wheel_installs_only_powerbot_with_its_data(venv: Venv) -> None:
    with zipfile.ZipFile(venv.wheel) as z:
        names = z.namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"powerbot", venv.wheel.name.split("-py3")[0] + ".dist-info"}, tops
    for rel in ("etc/powerbot.yaml", "etc/robots/powerbot.yaml", "etc/sim/default.yaml",
                "etc/trajectories/figure-eight.yaml", "arcos/datafiles.py"):
        assert f"powerbot/{rel}" in names
    assert not (venv.site_packages() / "etc").exists()
    assert not (venv.site_packages() / "control").exists()  # python-control's name stays free


@pytest.mark.slow
@pytest.mark.xdist_group("wheel")
def test_installed_commands_work_outside_the_checkout(venv: Venv) -> None:
    out = venv.powerbot("--version")
    assert out.stdout.strip() == "powerbot 0.1.0"
    log = venv.work / "x.jsonl"
    # the compact circle: the default R 31 m one trails its 1 m/s reference at the default
    # speed limit, and the divergence guard stops it (exit 6) after about 10 s
    venv.powerbot("run", "--lockstep", "--trajectory", "seed000-circle-compact", "--duration",
                  "12", "--log", str(log))
    session = next(json.loads(ln) for ln in log.read_text().splitlines()
                   if json.loads(ln)["event"] == "session")
    assert session["version"] == "0.1.0"
    # sim on a pty, then probe it through the same path a real robot is reached by
    link = venv.work / "robot"
    sim = subprocess.Popen([str(venv.bin / "powerbot"), "sim", "--link", str(link)],
                           cwd=venv.work, env=venv.env, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        assert sim.stdout is not None
        ready = json.loads(sim.stdout.readline())
        assert ready["event"] == "ready"
        probe = venv.powerbot("probe", str(link), "--seconds", "1")
        assert "powerbot" in probe.stdout.lower()
    finally:
        sim.terminate()
        sim.wait(timeout=30)
    venv.powerbot("report", str(log), "--out", str(venv.work / "report"))
    assert any((venv.work / "report").glob("*.png"))
    # the trajectory presets come from the wheel's package data
    venv.powerbot("run", "--lockstep", "--duration", "1", "--trajectory", "waypoints-square",
                  "--log", str(venv.work / "w.jsonl"))


@pytest.mark.slow
@pytest.mark.xdist_group("wheel")
def test_python_control_installs_beside_powerbot(venv: Venv) -> None:
    venv.python("-m", "pip", "install", "-q", "control", timeout=PIP_TIMEOUT_S)
    code = (
        "import control, powerbot.control\n"
        "from powerbot.control.references import reference_by_name\n"
        "g = control.tf([1.0], [1.0, 1.0])\n"
        "assert abs(control.dcgain(g) - 1.0) < 1e-12\n"
        "assert control.__file__ != powerbot.control.__file__\n"
        "s = reference_by_name('figure-eight').sample(1.0)\n"
        "assert s.v_m_s > 0\n"
        "print(control.__version__, powerbot.control.__name__)\n"
    )
    out = venv.python("-c", code)
    assert "powerbot.control" in out.stdout
    # and powerbot still runs with python-control installed
    venv.powerbot("run", "--lockstep", "--duration", "1", "--log", str(venv.work / "c.jsonl"))
