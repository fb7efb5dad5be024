"""Build step (the rest of the metadata is in pyproject.toml): the wheel carries the student
labs and the lectures as package data, ``coursekit/data/labs`` and ``coursekit/data/lectures``,
copied from the repository's ``labs/`` and ``lectures/``. Never ``solutions/``: the instructor's
notebooks hold the answers and the hidden checks."""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

COURSE_FOLDERS = ("labs", "lectures")


class BuildWithCourse(build_py):
    def run(self):
        super().run()
        if self.editable_mode:  # a checkout finds the repository's folders (coursekit.course)
            return
        for folder in COURSE_FOLDERS:
            target = Path(self.build_lib) / "coursekit" / "data" / folder
            target.mkdir(parents=True, exist_ok=True)
            for notebook in sorted(Path(folder).glob("*.ipynb")):
                shutil.copyfile(notebook, target / notebook.name)


setup(cmdclass={"build_py": BuildWithCourse})
