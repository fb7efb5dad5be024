"""The wheel, installed outside the repository, is a course: build it, install it into a fresh
venv in a temporary folder, ``coursekit init`` a course folder there, and run a lecture and a
lab's set-up cell in the ``coursekit`` kernel that ``init`` registered.

To stay fast and offline the fresh venv gets its third-party dependencies (torch, numpy,
Jupyter, ...) from the test environment's site-packages through a path file; coursekit itself
comes only from the wheel (the checkout's editable install is not on that path, which the
test checks)."""

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import zipfile
from email.parser import Parser
from pathlib import Path

import nbformat
import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]
SKIP = shutil.ignore_patterns(".git", ".venv", "build", "dist", "*.egg-info", "__pycache__",
                              ".pytest_cache", "tests", "benchmarks")


# The notebook runner the fresh venv runs: nbclient, the kernel talking over Unix sockets in
# a private folder (argv[3]) rather than TCP ports on localhost that another kernel may take.
EXECUTE = """\
import sys, nbformat
from jupyter_client.manager import KernelManager
from nbclient import NotebookClient
notebook, folder, sockets = sys.argv[1:4]
nb = nbformat.read(notebook, as_version=4)
km = KernelManager(kernel_name=nb.metadata.kernelspec.name, transport="ipc", ip=sockets)
NotebookClient(nb, km=km, timeout=240, startup_timeout=120,
               resources={"metadata": {"path": folder}}).execute()
nbformat.write(nb, notebook)
"""
KERNEL_TIMEOUT = 420  # seconds for one notebook, kernel start included (about 20 s when idle)


def _run(cmd, timeout=600, **kwargs):
    """Run ``cmd``; fail with its output if it fails, or if it (or anything it started, such
    as a kernel) is still running after ``timeout`` seconds: the whole process group is
    killed then, so a hang costs minutes, not the CI job."""
    proc = subprocess.Popen([str(c) for c in cmd], stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, **kwargs)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"{cmd[:3]} did not finish in {timeout} s (killed): {out[-2000:]}\n"
                    f"{err[-3000:]}", pytrace=False)
    finally:
        with contextlib.suppress(ProcessLookupError):  # a kernel left behind
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, f"{cmd}: {out[-2000:]}\n{err[-3000:]}"
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    # Build from a copy: building in the checkout would leave build/ behind.
    src = tmp_path_factory.mktemp("src") / "coursekit"
    shutil.copytree(ROOT, src, ignore=SKIP)
    out = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
          "--no-index", "-w", out, src])
    (path,) = out.glob("coursekit-*.whl")
    return path


def test_the_wheel_carries_labs_lectures_nets_and_no_solutions(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    for folder in ("labs", "lectures"):
        expected = {f"coursekit/data/{folder}/{p.name}" for p in (ROOT / folder).glob("*.ipynb")}
        assert expected and expected <= set(names), folder
    assert "coursekit/data/nets/trained_net_default.json" in names
    assert not [n for n in names if "solution" in n.lower()]
    with zipfile.ZipFile(wheel) as z:  # the labs are the student versions
        for name in names:
            if name.startswith("coursekit/data/labs/"):
                assert "### BEGIN SOLUTION" not in z.read(name).decode()
        meta = Parser().parsestr(z.read(next(n for n in names if n.endswith("METADATA")))
                                 .decode())
        assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert meta["License-Expression"] == "MIT" and meta["Keywords"]
    assert {"course", "sb3", "dev"} <= set(meta.get_all("Provides-Extra"))
    core = [Requirement(r) for r in meta.get_all("Requires-Dist") if "extra ==" not in r]
    assert {r.name for r in core} >= {"numpy", "torch", "gymnasium"}
    assert not {r.name for r in core} & {"jupyterlab", "nbval", "stable-baselines3"}


def test_installed_elsewhere_init_makes_a_course_that_runs(wheel, tmp_path, request):
    import importlib.metadata

    venv = tmp_path / "venv"
    base = getattr(sys, "_base_executable", sys.executable)
    _run([base, "-m", "venv", "--without-pip", venv])
    python = venv / "bin" / "python"
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"])
                .stdout.strip())
    borrowed = [p for p in sys.path if p.endswith("site-packages") and Path(p) != site]
    assert str(ROOT) not in borrowed
    (site / "test_environment.pth").write_text("\n".join(borrowed) + "\n")
    _run([python, "-m", "pip", "install", "--quiet", "--no-index", "--no-deps",
          "--ignore-installed", wheel])
    # every requirement of the wheel is met (by the borrowed site-packages)
    meta = importlib.metadata.Distribution.at(next(site.glob("coursekit-*.dist-info")))
    for text in meta.requires:
        req = Requirement(text)
        if req.marker is None or req.marker.evaluate({"extra": "course"}):
            version = importlib.metadata.version(req.name)
            assert req.specifier.contains(version, prereleases=True), (text, version)

    env = {k: v for k, v in os.environ.items() if not k.startswith(("JUPYTER", "PYTHON"))}
    # The kernel shares nothing with the other kernels on the machine (the suite's other
    # worker runs notebooks at the same time): no user-level kernels, its own IPython
    # folder (history database), runtime folder, and sockets (below).
    env["JUPYTER_DATA_DIR"] = str(tmp_path / "user-jupyter")
    env["JUPYTER_RUNTIME_DIR"] = str(tmp_path / "runtime")
    env["IPYTHONDIR"] = str(tmp_path / "ipython")
    # (a short path: a Unix socket's name must fit in 107 bytes)
    sockets = Path(tempfile.mkdtemp(prefix="coursekit-ipc-"))
    request.addfinalizer(lambda: shutil.rmtree(sockets, ignore_errors=True))
    course = tmp_path / "my course"
    done = _run([venv / "bin" / "coursekit", "init", course], cwd=tmp_path, env=env)
    assert "registered the Jupyter kernel 'coursekit'" in done.stdout
    spec = json.loads((venv / "share/jupyter/kernels/coursekit/kernel.json").read_text())
    assert Path(spec["argv"][0]) == python

    def execute(notebook: Path, extra: str):
        nb = nbformat.read(notebook, as_version=4)
        nb.cells.append(nbformat.v4.new_code_cell(extra))
        run_copy = tmp_path / f"run_{notebook.name}"
        nbformat.write(nb, run_copy)
        _run([python, "-c", EXECUTE, run_copy, notebook.parent, sockets / notebook.stem[:8]],
             timeout=KERNEL_TIMEOUT, cwd=tmp_path, env=env)
        return "".join(o.get("text", "") for o in nbformat.read(run_copy, 4).cells[-1].outputs)

    where = "import coursekit, sys; print(coursekit.__file__, sys.prefix, sep='\\n')"
    # a whole lecture, and Lecture 3's set-up reading the trained net from the package
    lecture = execute(course / "lectures" / "01_robot_in_a_room.ipynb", where)
    lecture3 = nbformat.read(course / "lectures" / "03_deeptraffic.ipynb", as_version=4)
    setup = next(c for c in lecture3.cells if "ORIGINAL_NET" in c.source)
    lecture3.cells = [setup]
    nbformat.write(lecture3, course / "lectures" / "lecture3_setup.ipynb")
    net = execute(course / "lectures" / "lecture3_setup.ipynb",
                  "print(from_convnetjs(ORIGINAL_NET)(np.ones((1, 30))), ORIGINAL_NET)")
    # a lab's set-up cell
    lab = nbformat.read(course / "labs" / "lab1_mdp.ipynb", as_version=4)
    lab.cells = [c for c in lab.cells if c.metadata.get("coursekit", {}).get("kind") == "setup"]
    assert len(lab.cells) == 1
    nbformat.write(lab, course / "labs" / "lab1_setup.ipynb")
    lab_out = execute(course / "labs" / "lab1_setup.ipynb", where)

    for out in (lecture, lab_out):  # coursekit from the wheel, in the fresh venv
        module, prefix = out.split()
        assert Path(module).is_relative_to(site) and Path(prefix) == venv
    assert str(site / "coursekit" / "data" / "nets") in net
