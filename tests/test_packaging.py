"""The two install routes (pip via pyproject.toml, conda via environment.yml) must not drift."""

import re
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]

# conda names that differ from the pip names, and conda-only helpers
CONDA_TO_PIP = {"pytorch-cpu": "torch"}
CONDA_ONLY = {"python", "pip", "pip:"}
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _split(requirement: str) -> tuple[str, str]:
    """("numpy", ">=1.26.4") from "numpy>=1.26.4" (pip) or "numpy>=1.26.4" (conda)."""
    name = re.split(r"[<>=!~;\[ ]", requirement, maxsplit=1)[0]
    bound = requirement[len(name):].split(";")[0].strip()
    return name.lower(), bound


def _pip_requirements() -> dict[str, str]:
    names = PROJECT["dependencies"] + [d for extra in PROJECT["optional-dependencies"].values()
                                       for d in extra]
    return dict(_split(n) for n in names if _split(n)[0] != "coursekit")  # [dev] = [course,sb3]+


def _conda_requirements() -> dict[str, str]:
    found = {}
    in_deps = False
    for line in (ROOT / "environment.yml").read_text().splitlines():
        if line.startswith("dependencies:"):
            in_deps = True
            continue
        match = re.match(r"^  - ([A-Za-z0-9_.:<>=-]+)", line)
        if in_deps and match:
            name, bound = _split(match.group(1).split("::")[-1])
            if name not in CONDA_ONLY:
                found[CONDA_TO_PIP.get(name, name)] = bound
    return found


def test_environment_yml_lists_the_same_packages_as_pyproject():
    pip, conda = set(_pip_requirements()), set(_conda_requirements())
    assert pip == conda, f"only in pyproject: {pip - conda}; only in environment.yml: {conda - pip}"


def test_environment_yml_has_the_same_lower_bounds():
    pip, conda = _pip_requirements(), _conda_requirements()
    for name, bound in pip.items():
        if name == "torch":  # pip: a lower bound, the exact build pinned by make install
            continue
        assert conda[name] == bound, f"{name}: pyproject {bound!r}, environment.yml {conda[name]!r}"


def test_environment_yml_is_conda_forge_only_with_torch_at_the_pip_pin():
    text = (ROOT / "environment.yml").read_text()
    channels = re.search(r"channels:\n((?:  - .*\n)+)", text).group(1)
    assert re.findall(r"- (\S+)", channels) == ["conda-forge", "nodefaults"]
    assert "pytorch::" not in text and "cpuonly" not in text
    pin = re.search(r"torch==([0-9.]+)", (ROOT / "Makefile").read_text()).group(1)
    assert _conda_requirements()["torch"] == f"=={pin}", "pytorch-cpu must be the pip pin's version"


def test_every_dependency_has_a_lower_bound():
    extras = PROJECT["optional-dependencies"]
    measured = [r for name in ("course", "sb3", "dev", "cluster") for r in extras[name]
                if not r.startswith("coursekit[")]
    for requirement in PROJECT["dependencies"] + measured:
        assert ">=" in requirement, f"{requirement}: no lower bound"


def test_the_library_is_light_and_the_extras_exist():
    core = {_split(r)[0] for r in PROJECT["dependencies"]}
    assert not core & {"jupyterlab", "nbval", "stable-baselines3", "pytest"}, core
    extras = PROJECT["optional-dependencies"]
    assert {"jupyterlab", "nbval"} <= {_split(r)[0] for r in extras["course"]}
    assert "stable-baselines3" in {_split(r)[0] for r in extras["sb3"]}
    assert "numba" in {_split(r)[0] for r in extras["fast"]}
    # make test installs [dev], which must bring everything the suite runs (SB3 and the
    # compiled engine included)
    brought = {name for r in extras["dev"] if r.startswith("coursekit[")
               for name in r.replace(" ", "")[len("coursekit["):-1].split(",")}
    assert {"course", "sb3", "fast"} <= brought, extras["dev"]
    assert re.search(r"-e '\.\[dev[],]", (ROOT / "Makefile").read_text())


def test_pypi_metadata_and_license():
    assert PROJECT["license"] == "MIT"  # an SPDX expression (PEP 639)
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert PROJECT["keywords"] and len(PROJECT["classifiers"]) >= 5
    assert not any(c.startswith("License ::") for c in PROJECT["classifiers"])
    assert PROJECT["entry-points"]["gymnasium.envs"]["coursekit"] == \
        "coursekit.envs:register_envs"


def test_conda_env_installs_the_package_itself():
    text = (ROOT / "environment.yml").read_text()
    assert "name: coursekit" in text and "- -e ." in text


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    commands = re.findall(r"```(?:sh|bash)?\n(.*?)```", readme, flags=re.DOTALL)
    test_command = commands[1].strip()
    assert test_command in ci, f"README's test command {test_command!r} is not what .ci/run runs"


def test_makefile_pins_torch():
    assert "torch==2.13.0" in (ROOT / "Makefile").read_text()
