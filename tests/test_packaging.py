"""The two install routes (pip via pyproject.toml, conda via environment.yml) must not drift."""

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# conda names that differ from the pip names, and conda-only helpers
CONDA_TO_PIP = {"pytorch": "torch"}
CONDA_ONLY = {"python", "pip", "pip:", "cpuonly"}


def _pip_packages() -> set[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = project["dependencies"] + [d for extra in project["optional-dependencies"].values()
                                       for d in extra]
    return {re.split(r"[<>=!~;\[ ]", name, maxsplit=1)[0].lower() for name in names}


def _conda_packages() -> set[str]:
    names = set()
    in_deps = False
    for line in (ROOT / "environment.yml").read_text().splitlines():
        if line.startswith("dependencies:"):
            in_deps = True
            continue
        match = re.match(r"^  - ([A-Za-z0-9_.:-]+)", line)
        if in_deps and match:
            name = match.group(1).split("::")[-1]
            name = re.split(r"[<>=]", name)[0].lower()
            if name not in CONDA_ONLY:
                names.add(CONDA_TO_PIP.get(name, name))
    return names


def test_environment_yml_lists_the_same_packages_as_pyproject():
    pip, conda = _pip_packages(), _conda_packages()
    assert pip == conda, f"only in pyproject: {pip - conda}; only in environment.yml: {conda - pip}"


def test_conda_env_installs_the_package_itself():
    text = (ROOT / "environment.yml").read_text()
    assert "name: coursekit" in text and "- -e ." in text


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    commands = re.findall(r"```(?:sh|bash)?\n(.*?)```", readme, flags=re.S)
    test_command = commands[1].strip()
    assert test_command in ci, f"README's test command {test_command!r} is not what .ci/run runs"


def test_makefile_pins_torch():
    assert "torch==2.13.0" in (ROOT / "Makefile").read_text()
