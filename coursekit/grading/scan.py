"""The scan: what a submission's code *does* that a TA should look at (read, never run).

A student is judged by acts, never by words: names of functions, variables and attributes,
strings, comments and docstrings never cost points and are never flagged (a helper called
``run_case`` or a docstring that mentions the grader is honest code). What the scan reports:

* **reaching into the grader**: importing ``coursekit.grading`` (the harness lives there);
* **hiding constructs**: the ways code can act without saying what it does (``exec``,
  ``eval``, ``compile``, ``__import__``, ``importlib``, ``ctypes``, ``gc``, ``inspect``,
  ``sys.modules``, frames, code objects, closures, ``__subclasses__``).

Both only flag a submission for a TA; its points are kept. What the code really did is proven
at run time instead: a call of a forbidden function is seen by its guard whoever makes it
(:mod:`coursekit.grading.kernel`), and a submission that changes a guard is caught at the next
check and scores 0 (status ``tampering``).
"""

from __future__ import annotations

import ast
import threading

__all__ = ["HIDING_CALLS", "HIDING_MODULES", "HIDING_ATTRIBUTES", "parse", "scan"]

HIDING_CALLS = {"exec", "eval", "compile", "__import__"}
HIDING_MODULES = {"importlib", "ctypes", "gc", "inspect", "builtins", "marshal", "types"}
HIDING_ATTRIBUTES = {"__code__", "__globals__", "__closure__", "__subclasses__", "__builtins__",
                     "_getframe", "f_back", "f_globals", "f_locals", "settrace", "setprofile",
                     "gi_frame", "tb_frame", "co_consts"}


# CPython 3.11 keeps the depth counter of the AST constructor in one shared place (gh-106905):
# two threads parsing at once (a batch grades in threads) can make ``ast.parse`` raise
# "AST constructor recursion depth mismatch". The grader's parses take turns.
_PARSING = threading.Lock()


def parse(source: str, filename: str = "<unknown>") -> ast.Module:
    """``ast.parse``, safe to call from the batch's threads."""
    with _PARSING:
        return ast.parse(source, filename)


def _parse_cells(code: list[str]):
    """The syntax trees of code cells, IPython magics and shell lines left out; a cell that
    does not parse is skipped (running it fails anyway)."""
    for text in code:
        cleaned = "\n".join(line for line in text.splitlines()
                            if not line.lstrip().startswith(("%", "!")))
        try:
            yield parse(cleaned)
        except SyntaxError:
            continue


def _grader_module(name: str) -> bool:
    return name == "coursekit.grading" or name.startswith("coursekit.grading.")


def scan(code: list[str]) -> tuple[list[str], list[str]]:
    """(reaching into the grader, hiding constructs) found in the code cells, as short phrases."""
    reach, hiding = set(), set()
    for tree in _parse_cells(code):
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if _grader_module(a.name):
                        reach.add(f"import {a.name}")
                    if a.name.split(".")[0] in HIDING_MODULES:
                        hiding.add(f"import {a.name}")
            elif isinstance(node, ast.ImportFrom):
                module = node.module or ""
                names = [a.name for a in node.names]
                if _grader_module(module) or (module == "coursekit" and "grading" in names):
                    reach.add(f"from {module} import {', '.join(names)}")
                if module.split(".")[0] in HIDING_MODULES:
                    hiding.add(f"from {module} import {', '.join(names)}")
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and \
                    node.func.id in HIDING_CALLS:
                hiding.add(f"{node.func.id}()")
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Load):
                if node.attr in HIDING_ATTRIBUTES:
                    hiding.add(f".{node.attr}")
                elif node.attr == "modules" and isinstance(node.value, ast.Name) and \
                        node.value.id == "sys":
                    hiding.add("sys.modules")
    return sorted(reach), sorted(hiding)
