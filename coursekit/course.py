"""The course's files as the package carries them: student labs, lectures, trained nets.

A wheel of coursekit holds ``coursekit/data/labs/*.ipynb`` (the student notebooks),
``coursekit/data/lectures/*.ipynb`` and ``coursekit/data/nets/`` (the trained networks the
lectures use); the build copies the first two from the repository's ``labs/`` and
``lectures/`` (``setup.py``). The instructor's ``solutions/`` are never in it. In a checkout of
the repository (an editable install) the same functions find the repository's folders.

``init_course(folder)`` (``coursekit init FOLDER``) copies the labs and lectures into a course
folder and registers the ``coursekit`` Jupyter kernel the notebooks ask for.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

__all__ = ["KERNEL_NAME", "course_notebooks", "init_course", "install_kernel", "trained_net"]

KERNEL_NAME = "coursekit"  # the kernelspec name in every lab's and lecture's metadata
_DATA = Path(__file__).resolve().parent / "data"
_CHECKOUT = Path(__file__).resolve().parents[1]  # the repository, when run from a checkout
FOLDERS = ("labs", "lectures")
NETS = {"default": "trained_net_default.json"}


def _folder(name: str) -> Path:
    for base in (_DATA, _CHECKOUT):
        if (base / name).is_dir() and any((base / name).glob("*.ipynb")):
            return base / name
    raise FileNotFoundError(f"the course's {name}/ notebooks are not installed with coursekit "
                            f"(looked in {_DATA} and {_CHECKOUT})")


def course_notebooks(folder: str) -> list[Path]:
    """The notebooks of ``folder``: "labs" (student notebooks) or "lectures"."""
    if folder not in FOLDERS:
        raise ValueError(f"folder must be one of {', '.join(FOLDERS)}, got {folder!r}")
    return sorted(_folder(folder).glob("*.ipynb"))


def trained_net(name: str = "default") -> Path:
    """The file of a trained net shipped with coursekit. "default": the course website's
    default DeepTraffic network, trained in the browser (a ConvNetJS ``Net.toJSON()`` file,
    load it with ``coursekit.deeptraffic.from_convnetjs``)."""
    if name not in NETS:
        raise ValueError(f"no trained net {name!r}; shipped: {', '.join(NETS)}")
    return _DATA / "nets" / NETS[name]


def install_kernel(display_name: str = "Python (coursekit)") -> Path:
    """Register this Python as the Jupyter kernel ``coursekit``: in this environment (a venv
    or conda env) when it is writable, else for the user. Returns the kernelspec folder."""
    from ipykernel.kernelspec import install

    if os.access(sys.prefix, os.W_OK):
        path = install(kernel_name=KERNEL_NAME, display_name=display_name, prefix=sys.prefix)
    else:
        path = install(kernel_name=KERNEL_NAME, display_name=display_name, user=True)
    return Path(path)


def init_course(folder, kernel: bool = True) -> dict[str, list[Path]]:
    """Copy the student labs and the lectures into ``folder``/labs and ``folder``/lectures
    and (``kernel``) register the ``coursekit`` kernel.

    A notebook already in ``folder`` is kept as it is (a student's work is never
    overwritten). Returns {"copied": [...], "kept": [...]} and, with ``kernel``,
    {"kernel": [kernelspec folder]}.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise NotADirectoryError(f"{folder} exists and is not a folder")
    done: dict[str, list[Path]] = {"copied": [], "kept": []}
    for name in FOLDERS:
        target = folder / name
        target.mkdir(parents=True, exist_ok=True)
        for notebook in course_notebooks(name):
            dest = target / notebook.name
            if dest.exists():
                done["kept"].append(dest)
            else:
                shutil.copyfile(notebook, dest)
                done["copied"].append(dest)
    if kernel:
        done["kernel"] = [install_kernel()]
    return done
