"""Checks for graded lab questions: instant feedback for students, the same checks for the grader.

A lab module (for example :mod:`coursekit.labs.lab1`) declares its questions::

    lab = Lab("lab1_mdp")

    @lab.question("q1", name="q_from_values", points=2, forbid=["coursekit.mdp.q_values"])
    def q1(world, V, gamma):                  # the reference answer
        return mdp.q_values(world, V, gamma)

    @q1.public_cases
    def _():                                  # cases a student sees and runs with check()
        return [Case(robot_in_a_room(), np.zeros(11), 1.0)]

    check = lab.check                          # students call check("q1", q_from_values)

Hidden cases live in instructor-only cells of the solution notebook (``@lab.hidden_cases("q1")``)
and draw fresh inputs from the grader's random generator, so knowing them does not reveal the
answers.

Everything that crosses the boundary between a student's kernel and the grader is *plain
data* (:func:`encode` / :func:`decode`): numbers, strings, lists, dicts and numpy arrays, plus
grid worlds described by their layout. The grader compares that data with the reference in its
own process, so no object a student returns (say one whose ``__eq__`` is always true) is ever
trusted.
"""

from __future__ import annotations

import base64
import contextlib
import copy
import functools
import hashlib
import math
import signal
import sys
import threading
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["AnswerTypeError", "Case", "EncodeError", "Lab", "Outcome", "Question", "TimeLimitExceeded",
           "cached_by_data", "compare", "decode", "encode", "register_codec", "time_limit"]

_PACKAGE_DIR = str(Path(__file__).resolve().parent)


# ----------------------------------------------------------------------------------------------
# Plain data
# ----------------------------------------------------------------------------------------------
class EncodeError(TypeError):
    """A value cannot be turned into plain data."""


class AnswerTypeError(TypeError):
    """Raised by a question's harness when the answer returned something of the wrong kind
    (a float where a torch scalar with a gradient is needed, say). The message says what came
    back and what was expected; it is reported as it is, not as an error in the student's
    code."""


#: The most numbers an answer may hold in all (an honest Lab 3 net of 1024-512 hidden units has
#: 1.6 million weights).
MAX_NUMBERS = 20_000_000


#: The domain types that may cross as plain data: ``type -> (marker, encode, decode)``, filled
#: by :func:`register_codec` from the modules that define the types (this module knows none).
_CODECS: dict[type, tuple[str, Callable, Callable]] = {}
_DECODERS: dict[str, Callable] = {}


def register_codec(cls: type, tag: str, encode: Callable, decode: Callable) -> None:
    """Let values of exactly ``cls`` (checked by identity, never by name; subclasses are
    refused) cross as plain data, as ``{"__<tag>__": encode(value)}``.

    ``encode(value)`` returns JSON-able plain data (it may call this module's :func:`encode`
    for arrays); ``decode(data)`` builds the value again from untrusted data, so it checks
    sizes before it allocates. A trained net travels as its config and weights: data, never
    code. The module that defines ``cls`` registers it when it is imported.
    """
    marker = f"__{tag}__"
    if _DECODERS.get(marker, decode) is not decode or marker in _BUILTIN_MARKERS:
        raise ValueError(f"the tag {tag!r} is taken")
    _CODECS[cls] = (marker, encode, decode)
    _DECODERS[marker] = decode


_BUILTIN_MARKERS = ("__ndarray__", "__npint__", "__float__", "__tuple__", "__dict__")


def encode(value: Any, _depth: int = 0) -> Any:
    """Turn a value into JSON-able plain data; refuse anything else with a clear message.

    Arrays travel as their raw bytes (base64), so a net of a million weights is a few MB.
    Domain types cross as what their :func:`register_codec` codec makes of them.
    """
    if _depth > 20:
        raise EncodeError("the value is nested too deeply")
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, np.integer) and _depth == 0:
        # an answer that is a numpy integer stays one, so a check can ask for a Python int
        return {"__npint__": int(value), "dtype": value.dtype.str}
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else {"__float__": repr(v)}
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise EncodeError(f"an array of dtype {value.dtype}; expected numbers")
        if value.size > MAX_NUMBERS:
            raise EncodeError(f"an array of {value.size} numbers, more than {MAX_NUMBERS}")
        data = np.ascontiguousarray(value, dtype=value.dtype.newbyteorder("<"))
        return {"__ndarray__": base64.b64encode(data.tobytes()).decode("ascii"),
                "dtype": data.dtype.str, "shape": list(value.shape)}
    if isinstance(value, (list, tuple)):
        items = [encode(v, _depth + 1) for v in value]
        return items if isinstance(value, list) else {"__tuple__": items}
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise EncodeError("a dict with non-string keys")
        return {"__dict__": {k: encode(v, _depth + 1) for k, v in value.items()}}
    codec = _CODECS.get(type(value))
    if codec is not None:
        marker, to_data, _ = codec
        return {marker: to_data(value)}
    raise EncodeError(f"a {type(value).__module__}.{type(value).__qualname__} object")


def cached_by_data(fn: Callable) -> Callable:
    """``fn(obj)``, computed once per distinct ``obj.to_data()`` (a trained net's settings and
    the bytes of its weights, ``"state_dict"``): a judge that drives a net for minutes judges
    the same net once, however many cases ask."""
    results: dict[str, Any] = {}

    @functools.wraps(fn)
    def cached(obj):
        data = obj.to_data()
        digest = hashlib.sha256(repr({k: v for k, v in data.items()
                                      if k != "state_dict"}).encode())
        for value in data.get("state_dict", {}).values():
            digest.update(np.ascontiguousarray(value).tobytes())
        key = digest.hexdigest()
        if key not in results:
            results[key] = fn(obj)
        return results[key]
    return cached


def _decode_array(data: dict) -> np.ndarray:
    dtype = np.dtype(str(data["dtype"]))
    shape = data["shape"]
    if dtype.kind not in "biuf" or not isinstance(shape, list) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape):
        raise ValueError("an array must have a numeric dtype and a shape of whole numbers")
    size = math.prod(shape)
    if size > MAX_NUMBERS:
        raise ValueError(f"an array of {size} numbers, more than {MAX_NUMBERS}")
    raw = data["__ndarray__"]
    if not isinstance(raw, str) or len(raw) > 4 * (size * dtype.itemsize + 2) // 3 + 4:
        raise ValueError(f"the array's data does not fit its shape {tuple(shape)}")
    buffer = base64.b64decode(raw, validate=True)
    if len(buffer) != size * dtype.itemsize:
        raise ValueError(f"the array's data does not fit its shape {tuple(shape)}")
    return np.frombuffer(buffer, dtype=dtype).reshape(shape).copy()


def decode(data: Any, _depth: int = 0) -> Any:
    """The inverse of :func:`encode`; sizes are checked before anything is allocated."""
    if _depth > 40:
        raise ValueError("the value is nested too deeply")
    if isinstance(data, list):
        return [decode(v, _depth + 1) for v in data]
    if not isinstance(data, dict):
        return data
    if "__ndarray__" in data:
        return _decode_array(data)
    if "__npint__" in data:
        dtype = np.dtype(str(data["dtype"]))
        if dtype.kind not in "iu":
            raise ValueError(f"not plain data: an integer of dtype {dtype}")
        return dtype.type(int(data["__npint__"]))
    if "__float__" in data:
        return float(data["__float__"])
    if "__tuple__" in data:
        return tuple(decode(v, _depth + 1) for v in data["__tuple__"])
    if "__dict__" in data:
        return {k: decode(v, _depth + 1) for k, v in data["__dict__"].items()}
    for marker, from_data in _DECODERS.items():
        if marker in data:
            return from_data(data[marker])
    raise ValueError(f"not plain data: {sorted(data)}")


# ----------------------------------------------------------------------------------------------
# Comparing a student's answer with the reference
# ----------------------------------------------------------------------------------------------
def _describe(value) -> str:
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    return f"a {type(value).__name__}"


def compare(expected, got, atol: float = 1e-6, where: Callable[[tuple], str] | None = None):
    """``None`` if ``got`` matches ``expected``, else a message saying what differs.

    Arrays are compared by shape, kind (integer vs float) and values within ``atol``; ``where``
    turns an array index into words (e.g. "state 3 (row 0, col 3)").
    """
    if isinstance(expected, np.ndarray):
        try:
            got_arr = np.asarray(got)
        except Exception:  # noqa: BLE001 - anything a student returns
            return f"expected an array of shape {expected.shape}, got {_describe(got)}"
        if got_arr.dtype.kind not in "biuf":
            return f"expected an array of numbers with shape {expected.shape}, got {_describe(got)}"
        if got_arr.shape != expected.shape:
            return f"expected shape {expected.shape}, got shape {got_arr.shape}"
        if expected.dtype.kind in "iu" and got_arr.dtype.kind == "f":
            if not np.all(got_arr == np.round(got_arr)):
                return f"expected integers (dtype {expected.dtype}), got floats that are not whole"
        if not np.isfinite(got_arr).all():
            return "the answer contains NaN or infinite values"
        diff = np.abs(got_arr.astype(np.float64) - expected.astype(np.float64))
        if diff.size and diff.max() > atol:
            index = np.unravel_index(int(np.argmax(diff)), diff.shape)
            at = where(index) if where else f"index {tuple(int(i) for i in index)}"
            n_bad = int((diff > atol).sum())
            return (f"value at {at}: expected {expected[index]:.6g}, got {got_arr[index]:.6g} "
                    f"({n_bad} of {diff.size} entries differ by more than {atol:g})")
        return None
    if isinstance(expected, (float, int)) and not isinstance(expected, bool):
        if not isinstance(got, (int, float, np.integer, np.floating)) or isinstance(got, bool):
            return f"expected a number, got {_describe(got)}"
        return None if abs(float(got) - expected) <= atol else f"expected {expected:.6g}, got {float(got):.6g}"
    if isinstance(expected, (tuple, list)):
        if not isinstance(got, (tuple, list)) or len(got) != len(expected):
            return f"expected {len(expected)} values, got {_describe(got)}"
        for i, (e, g) in enumerate(zip(expected, got)):
            message = compare(e, g, atol, where)
            if message:
                return f"item {i}: {message}"
        return None
    return None if type(got) is type(expected) and got == expected else \
        f"expected {expected!r}, got {got!r}"


# ----------------------------------------------------------------------------------------------
# A time limit on a student's code
# ----------------------------------------------------------------------------------------------
class TimeLimitExceeded(BaseException):
    """Raised in code that ran past its :func:`time_limit`. A ``BaseException``, as
    ``KeyboardInterrupt`` is, so that a student's ``except Exception`` does not swallow it."""


def _timer_free() -> bool:
    """Whether :func:`time_limit` can arm its timer here: SIGALRM exists (POSIX), this is the
    main thread (only it receives signals; a Jupyter kernel runs its cells there) and no other
    real-time timer is running (an outer limit already guards the code)."""
    return hasattr(signal, "setitimer") and \
        threading.current_thread() is threading.main_thread() and \
        signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


@contextlib.contextmanager
def time_limit(seconds: float, error: Callable[[], BaseException] = TimeLimitExceeded):
    """Raise ``error()`` in the block once it has run for ``seconds`` of wall-clock time, and
    again every second after that if the code catches it.

    An interval timer (``signal.setitimer``) interrupts the code between two bytecodes, also in
    a loop that never calls anything of ours, so an answer that never returns is stopped
    wherever it is. Where no timer can be armed (see :func:`_timer_free`: Windows, another
    thread, an outer limit already running) the block runs without a limit of its own.
    """
    if not _timer_free():
        yield
        return

    armed = [True]  # cleared first on the way out: an alarm still pending then raises nothing

    def on_alarm(signum, frame):
        if armed[0]:
            raise error()

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds, 1.0)
    try:
        yield
    finally:
        armed[0] = False
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


# ----------------------------------------------------------------------------------------------
# Questions
# ----------------------------------------------------------------------------------------------
@dataclass
class Case:
    """One input to a question: positional and keyword arguments plus a short description."""

    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    description: str = ""

    def __init__(self, *args, description: str = "", **kwargs):
        self.args, self.kwargs, self.description = args, kwargs, description

    def to_data(self) -> dict:
        return {"args": encode(list(self.args)), "kwargs": encode(self.kwargs),
                "description": self.description}

    @classmethod
    def from_data(cls, data: dict) -> Case:
        return cls(*decode(data["args"]), description=data["description"],
                   **decode(data["kwargs"]))


@dataclass
class Outcome:
    """The result of one case: passed or not, and a message a student may read."""

    passed: bool
    message: str
    description: str = ""


class Question:
    """A graded question: the student's object ``name`` is compared with ``reference``.

    ``kind="function"``: the student writes a function; each case calls it with the case's
    arguments. ``kind="value"``: the student assigns a value (an analysis answer); ``reference``
    then takes the student's value and returns ``None`` if it is right, else a message.
    ``judge(case, expected, got)`` can replace the default comparison, returning ``None`` or a
    message. ``forbid`` lists coursekit functions the answer must not call (dotted names).
    ``partial``: points in proportion to the cases passed, else all or nothing. ``cell``: the
    id of the answer cell, if not ``qid`` (two questions can judge the same answer).
    ``uses``: the ids of earlier questions whose functions the answer calls (a failure they
    cause is reported as theirs). ``expects``: what the answer should be, in words, for the
    message when it is something else. ``untouched``: the answer must leave the arrays passed
    to it as they were (it returns a new one).
    ``harness``: a module-level function ``harness(answer, *args, **kwargs) -> plain data``
    that calls a function answer on a case where the answer runs (e.g. building torch
    networks from the case's data and returning what the answer did to them); the
    reference goes through the same harness in the grader's process.
    ``time_limit``: seconds a function answer may take on one case of :meth:`Lab.check`
    before it is stopped (an answer whose loop never ends); ``slow_hint`` then says what to
    look at. The grader has its own limit per check (``GradeOptions.cell_timeout``).
    """

    def __init__(self, qid, name, points, reference, kind="function", forbid=(), atol=1e-6,
                 partial=True, judge=None, where=None, title="", cell=None, uses=(),
                 expects="numbers or numpy arrays", untouched=False, harness=None,
                 time_limit=None, slow_hint="it probably never stops: check the condition "
                 "that ends its loop"):
        if kind not in ("function", "value"):
            raise ValueError(f"kind must be 'function' or 'value', got {kind!r}")
        self.id, self.name, self.points, self.reference = qid, name, float(points), reference
        self.kind, self.forbid, self.atol, self.partial = kind, list(forbid), atol, partial
        self.judge, self.where, self.title = judge, where, title
        self.cell = cell or qid
        self.uses, self.expects, self.untouched = tuple(uses), expects, untouched
        self.harness = harness
        self.time_limit, self.slow_hint = time_limit, slow_hint
        self._public: Callable[[], list[Case]] = lambda: [Case()] if kind == "value" else []
        self.hidden: list[Callable[[np.random.Generator], list[Case]]] = []

    def public_cases(self, fn: Callable[[], list[Case]]):
        """Decorator: the function returning this question's public cases."""
        self._public = fn
        return fn

    def cases(self, rng: np.random.Generator | None = None) -> list[Case]:
        """Public cases, then (given a generator) the hidden ones."""
        cases = list(self._public())
        if rng is not None:
            for make in self.hidden:
                cases.extend(make(rng))
        return cases

    def changed_message(self, changed: list[int]) -> str:
        """The sentence for an answer that changed the arrays at these argument positions."""
        import inspect

        try:
            names = list(inspect.signature(self.reference).parameters)
        except (TypeError, ValueError):
            names = []
        which = ", ".join(names[i] if i < len(names) else f"argument {i + 1}" for i in changed)
        return (f"{self.name} changed the array passed to it ({which}), the caller's own: work "
                f"on a copy ({names[changed[0]] if changed[0] < len(names) else 'x'} = "
                f"{names[changed[0]] if changed[0] < len(names) else 'x'}.copy()) and return it")

    def judge_answer(self, case: Case, got) -> Outcome:
        """Compare a (decoded, plain-data) answer with the reference, in the grader's process."""
        if self.kind == "value":  # a case's arguments, if any, say what to judge against
            message = (f"not answered yet: set {self.name}" if got is None
                       else self.reference(got, *case.args, **case.kwargs))
        else:
            expected = self.call(self.reference, case)
            if self.judge is not None:
                message = self.judge(case, expected, got)
            else:
                where = self.where(case) if self.where else None
                message = compare(expected, got, self.atol, where)
        return Outcome(message is None, message or "passed", case.description)

    def call(self, answer, case: Case):
        """A function answer called on a case (through the harness, if any)."""
        args, kwargs = copy.deepcopy(case.args), copy.deepcopy(case.kwargs)
        if self.harness is not None:
            return self.harness(answer, *args, **kwargs)
        return answer(*args, **kwargs)

    @property
    def harness_name(self) -> str | None:
        """``module:function`` of the harness, for the grader's kernel."""
        h = self.harness
        return None if h is None else f"{h.__module__}:{h.__qualname__}"

    def score(self, outcomes: list[Outcome]) -> float:
        if not outcomes:
            return 0.0
        passed = sum(o.passed for o in outcomes)
        if self.partial:
            return round(self.points * passed / len(outcomes), 4)
        return self.points if passed == len(outcomes) else 0.0


_MISSING = object()  # the student's name is not defined
_MISSING_ARG = object()  # check() called without an answer


class Lab:
    """The questions of one lab, in order, and the student-facing :meth:`check`."""

    def __init__(self, name: str):
        self.name = name
        self.questions: dict[str, Question] = {}

    def question(self, qid: str, name: str, points: float, **options):
        """Decorator registering the reference answer of question ``qid``."""
        def register(reference):
            q = Question(qid, name, points, reference, **options)
            self.questions[qid] = q
            return q
        return register

    def hidden_cases(self, qid: str):
        """Decorator for instructor-only case generators ``fn(rng) -> list[Case]``."""
        def register(fn):
            self[qid].hidden.append(fn)
            return fn
        return register

    def __getitem__(self, qid: str) -> Question:
        if qid not in self.questions:
            raise KeyError(f"{self.name} has no question {qid!r}; its questions are "
                           f"{', '.join(self.questions)}")
        return self.questions[qid]

    @property
    def max_points(self) -> float:
        return sum(q.points for q in self.questions.values())

    def dependency_note(self, qid: str, failing: set[str]) -> str:
        """For the grader: a sentence naming the questions ``qid`` uses that failed checks of
        their own (``failing``), or "" if none did."""
        bad = [self[d] for d in self[qid].uses if d in failing]
        if not bad:
            return ""
        names = " and ".join(f"{d.name} ({d.id})" for d in bad)
        verb = "fails" if len(bad) == 1 else "fail"
        return (f"this question uses {names}, which {verb} checks of {'its' if len(bad) == 1 else 'their'} "
                f"own: fix {'it' if len(bad) == 1 else 'them'} first; the failures here may come "
                f"from {'it' if len(bad) == 1 else 'them'}")

    def not_answered_message(self, qid: str, problem: str) -> str:
        """A sentence for an answer that could not be sent as data (``problem``: what it is)."""
        q = self[qid]
        if q.kind == "value":
            return f"{q.name} is {problem}: expected {q.expects}"
        return f"{q.name} returned {problem}; expected {q.expects}"

    # -- students ------------------------------------------------------------------------------
    def check(self, qid: str, answer=_MISSING_ARG, *, quiet: bool = False) -> CheckReport:
        """Run the public checks of question ``qid`` on ``answer`` and print what happened.

        ``answer`` is the student's function (or, for analysis questions, their value); left
        out, it is looked up by the question's name in the caller's (the notebook's) globals.
        Never raises: a problem in the student's code is reported as a failed case with the
        part of the traceback that is theirs.
        """
        q = self[qid]
        if answer is _MISSING_ARG:
            answer = sys._getframe(1).f_globals.get(q.name, _MISSING)
        namespace = sys._getframe(1).f_globals
        outcomes = []
        for case in q.cases():
            with _recording(self, q, namespace) as recorders:
                outcome = _run_public_case(q, case, answer)
            # an answer that never returns would take as long on every other case
            last = outcome.message.startswith(("not implemented", _TOO_SLOW))
            if not outcome.passed:
                outcome = _blame_dependency(recorders, outcome)
            outcomes.append(outcome)
            if last:
                break
        report = CheckReport(q, outcomes)
        if not quiet:
            print(report)
        return report


@dataclass
class CheckReport:
    question: Question
    outcomes: list[Outcome]

    @property
    def passed(self) -> bool:
        return bool(self.outcomes) and all(o.passed for o in self.outcomes)

    def __str__(self):
        q = self.question
        n = sum(o.passed for o in self.outcomes)
        points = f"{q.points:g} point" + ("" if q.points == 1 else "s")
        if q.kind == "value" and len(self.outcomes) == 1:
            o = self.outcomes[0]
            verdict = "correct" if o.passed else o.message
            return f"{q.id} ({q.name}, {points}): {verdict}"
        lines = [f"{q.id} ({q.name}, {points}): {n}/{len(self.outcomes)} checks passed"]
        for o in self.outcomes:
            mark = "PASS" if o.passed else "FAIL"
            lines.append(f"  [{mark}] {o.description}" + ("" if o.passed else f"\n         {o.message}"))
        if self.passed:
            lines.append("  All public checks pass. The grader also runs hidden checks on fresh inputs.")
        return "\n".join(lines)

    def __bool__(self):
        return self.passed

    def __repr__(self):
        n = sum(o.passed for o in self.outcomes)
        return f"<CheckReport {self.question.id}: {n}/{len(self.outcomes)} passed>"

    def _ipython_display_(self):
        pass  # check() has printed the report already; a notebook shows nothing more


def student_traceback(exc: BaseException) -> str:
    """The traceback of an exception with coursekit's own frames left out."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__)
              if not f.filename.startswith(_PACKAGE_DIR)]
    text = "".join(traceback.format_list(frames[-3:]))
    return f"{text}{type(exc).__name__}: {exc}".rstrip()  # (the first frame keeps its indent)


def changed_arguments(before: tuple, after: tuple) -> list[int]:
    """The positions of the numpy arrays in ``after`` that differ from their copies ``before``."""
    return [i for i, (b, a) in enumerate(zip(before, after)) if isinstance(b, np.ndarray) and
            not (isinstance(a, np.ndarray) and a.shape == b.shape and
                 np.array_equal(a, b, equal_nan=b.dtype.kind == "f"))]


_MAX_RECORDED = 2000  # calls of a dependency recorded per case, judged when the case fails


class _Recorder:
    """Stands in for a student's function of an earlier question while a case runs, and
    records its calls (as plain data) and whether it raised."""

    def __init__(self, question: Question, fn):
        self.question, self.fn = question, fn
        self.calls: list = []
        self.error: BaseException | None = None

    def __call__(self, *args, **kwargs):
        # a call on NaN, infinite or huge inputs says nothing about this function: they came
        # from the caller (e.g. a value iteration whose values grow without bound)
        record = len(self.calls) < _MAX_RECORDED and _plausible(args + tuple(kwargs.values()))
        if record:
            try:
                data = Case(*args, **kwargs).to_data()
            except (EncodeError, ValueError):
                record = False
        try:
            result = self.fn(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 - re-raised; remembered to blame it
            # (a time limit that ran out while this was running is not this function's error)
            if self.error is None and not isinstance(exc, TimeLimitExceeded):
                self.error = exc
            raise
        if record:
            try:
                self.calls.append((data, encode(result)))
            except EncodeError as exc:
                self.calls.append((data, exc))
        return result


#: The largest input a recorded call may hold: the dependency's judge compares with an absolute
#: tolerance (1e-6 and up), which tells a mistake from rounding (1e-16 of the values, times a
#: few operations) only for values well below 1e9. No case's honest inputs come near it.
_MAX_JUDGED_INPUT = 1e6


def _plausible(values) -> bool:
    """Whether the float arrays among ``values`` are finite and below _MAX_JUDGED_INPUT."""
    return all(np.isfinite(v).all() and (v.size == 0 or np.abs(v).max() <= _MAX_JUDGED_INPUT)
               for v in values if isinstance(v, np.ndarray) and v.dtype.kind == "f")


class _recording:
    """While a case of ``q`` runs, the functions of the questions it uses are recorders."""

    def __init__(self, lab: Lab, q: Question, namespace: dict):
        self.namespace = namespace
        self.recorders = {}
        for qid in q.uses:
            dep = lab[qid]
            fn = namespace.get(dep.name)
            if callable(fn) and not isinstance(fn, _Recorder):
                self.recorders[dep.name] = _Recorder(dep, fn)

    def __enter__(self):
        self.namespace.update(self.recorders)
        return list(self.recorders.values())

    def __exit__(self, *exc):
        for name, recorder in self.recorders.items():
            if self.namespace.get(name) is recorder:
                self.namespace[name] = recorder.fn
        return False


def _blame_dependency(recorders: list[_Recorder], outcome: Outcome) -> Outcome:
    """A failed case's outcome, with the blame on an earlier question if one of its functions
    raised or returned a wrong result while the case ran."""
    for r in recorders:
        dep = r.question
        who = f"{dep.name} ({dep.id})"
        if isinstance(r.error, NotImplementedError):
            return Outcome(False, f"not implemented yet: this uses {who}, which is not written "
                           f"yet: write it first", outcome.description)
        if r.error is not None:
            return Outcome(False, f"{who} raised an error on this input, fix it first:\n"
                           + student_traceback(r.error), outcome.description)
        for data, result in r.calls:
            if isinstance(result, EncodeError):
                why = f"it returned {result}, expected {dep.expects}"
            else:
                try:
                    verdict = dep.judge_answer(Case.from_data(data), decode(result))
                except Exception:  # noqa: BLE001 - a call the reference cannot judge
                    continue
                if verdict.passed:
                    continue
                why = verdict.message
            return Outcome(False, f"{who} is wrong on this input, fix it first ({why})",
                           outcome.description)
    return outcome


_TOO_SLOW = "stopped after"  # how the message of an answer that ran out of time begins


def _run_public_case(q: Question, case: Case, answer) -> Outcome:
    if answer is _MISSING:
        return Outcome(False, f"{q.name} is not defined yet: run the cell that defines it",
                       case.description)
    if answer is None and q.kind == "value":
        return Outcome(False, f"not answered yet: set {q.name}", case.description)
    try:
        if q.kind == "value":
            got = answer
        else:
            if not callable(answer):
                return Outcome(False, f"expected a function, got {type(answer).__name__}",
                               case.description)
            limit = time_limit(q.time_limit) if q.time_limit else contextlib.nullcontext()
            if q.untouched:
                args = copy.deepcopy(case.args)
                with limit:
                    got = answer(*args, **copy.deepcopy(case.kwargs))
                changed = changed_arguments(case.args, args)
                if changed:
                    return Outcome(False, q.changed_message(changed), case.description)
            else:
                with limit:
                    got = q.call(answer, case)
        got = decode(encode(got))  # exactly what the grader will see
    except TimeLimitExceeded:
        return Outcome(False, f"{_TOO_SLOW} {q.time_limit:g} s: {q.name} did not return on this "
                       f"input; {q.slow_hint}. The "
                       "other checks were not run", case.description)
    except NotImplementedError:
        return Outcome(False, "not implemented yet: replace `raise NotImplementedError` in the "
                       f"cell that defines {q.name} with your code", case.description)
    except EncodeError as exc:
        what = f"{q.name} is {exc}:" if q.kind == "value" else f"{q.name} returned {exc};"
        return Outcome(False, f"{what} expected {q.expects}", case.description)
    except AnswerTypeError as exc:  # the harness's own check of what came back
        return Outcome(False, str(exc), case.description)
    except Exception as exc:  # noqa: BLE001 - the student's error, reported not raised
        return Outcome(False, "your code raised an error:\n" + student_traceback(exc),
                       case.description)
    try:
        return q.judge_answer(case, got)
    except Exception as exc:  # noqa: BLE001 - e.g. an answer of a shape the judge cannot use
        return Outcome(False, f"the answer could not be checked: {type(exc).__name__}: {exc}",
                       case.description)
