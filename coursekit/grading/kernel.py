"""The grader's harness inside a student's kernel: guards, lab views, one case at a time.

The worker (:mod:`coursekit.grading.worker`) runs these functions in the kernel through
``__import__`` so that no name of the harness lands in the student's namespace:

* :func:`install` puts the sandbox's view of the lab modules in place (``coursekit.labs.*``
  without reference answers, see :mod:`coursekit.grading.sandbox`) and guards the functions the
  questions forbid **by identity**: each guarded function object gets a new ``__code__`` that
  reports the call and runs a private copy of the original. Every way of reaching the function
  (a re-export, an alias, ``functools.partial``, a bound method, a default argument) reaches the
  same object and so the same guard; there is no keyword or attribute that turns it off. The
  first call of each guarded function in a cell or a check is announced at once on the kernel's
  output channel, which the worker reads in its own process: a report cannot be taken back.
* :func:`run_case` calls the student's function on one case's inputs and displays the result
  encoded as plain data (:func:`coursekit.checking.encode`).
"""

from __future__ import annotations

import copy
import json
import sys
import threading
import types
import warnings

MIME_RESULT = "application/x-coursekit-result+json"
MIME_CALL = "application/x-coursekit-call+json"

_PACKAGE = __file__.rsplit("/grading/", 1)[0] + "/"  # coursekit's own source files
_local = threading.local()  # .paused: calls made by the harness itself (encoding) do not count


def _paused() -> bool:
    return getattr(_local, "paused", 0) > 0


class _Pause:
    def __enter__(self):
        _local.paused = getattr(_local, "paused", 0) + 1

    def __exit__(self, *exc):
        _local.paused -= 1


def _trampoline_code(n_free: int, dispatch, name: str, qualname: str) -> types.CodeType:
    """A code object ``(*args, **kwargs) -> dispatch(args, kwargs)`` with ``n_free`` free
    variables (a function's ``__code__`` can only be swapped for one with as many)."""
    free = [f"_f{i}" for i in range(n_free)]
    lines = ["def _outer():", f"    {' = '.join(free)} = None" if free else "    pass",
             "    def _guarded(*args, **kwargs):"]
    lines += [f"        {v}" for v in free]
    lines += ["        return '__dispatch__'(args, kwargs)", "    return _guarded"]
    source = "\n".join(lines) + "\n"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SyntaxWarning)  # calling a str constant, on purpose
        outer = compile(source, "<coursekit guard>", "exec")
    outer_code = next(c for c in outer.co_consts if isinstance(c, types.CodeType))
    code = next(c for c in outer_code.co_consts if isinstance(c, types.CodeType))
    consts = tuple(dispatch if c == "__dispatch__" else c for c in code.co_consts)
    return code.replace(co_consts=consts, co_name=name, co_qualname=qualname)


def _private_helpers(fn, module) -> list:
    """The module's private functions that ``fn`` uses, transitively (by the names its code
    loads): forbidding a function forbids the helpers that do its work."""
    found, todo = [], [fn.__code__]
    while todo:
        code = todo.pop()
        for name in code.co_names:
            obj = module.__dict__.get(name)
            if name.startswith("_") and isinstance(obj, types.FunctionType) and \
                    obj.__module__ == module.__name__ and obj not in found and obj is not fn:
                found.append(obj)
                todo.append(obj.__code__)
        todo.extend(c for c in code.co_consts if isinstance(c, types.CodeType))
    return found


def forbidden_functions(names: list[str]) -> dict[str, types.FunctionType]:
    """Dotted name -> function object for every function the names forbid: each named
    function, the private helpers it uses, and every function a named *module* defines."""
    import importlib

    out: dict[str, types.FunctionType] = {}

    def add(module, fn):
        out.setdefault(f"{module.__name__}.{fn.__qualname__}", fn)

    for dotted in names:
        try:
            module = importlib.import_module(dotted)
            for obj in list(vars(module).values()):
                if isinstance(obj, types.FunctionType) and obj.__module__ == module.__name__:
                    add(module, obj)
            continue
        except ImportError:
            pass
        module_name, attr = dotted.rsplit(".", 1)
        module = importlib.import_module(module_name)
        fn = inspect_unwrap(getattr(module, attr))
        if not isinstance(fn, types.FunctionType):
            raise TypeError(f"{dotted} is not a function")
        add(module, fn)
        for helper in _private_helpers(fn, module):
            add(module, helper)
    return out


def inspect_unwrap(fn):
    while hasattr(fn, "__wrapped__") and not isinstance(fn, types.FunctionType):
        fn = fn.__wrapped__
    return fn


def install_guards(names: list[str], announce) -> dict[types.FunctionType, types.CodeType]:
    """Guard every function ``names`` forbid; returns function -> guard code (for
    :func:`guards_intact`). ``announce(name)`` reports a call out of this process."""
    installed = {}
    for dotted, fn in forbidden_functions(names).items():
        if fn in installed:
            continue
        clone = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__, fn.__defaults__,
                                   fn.__closure__)
        clone.__kwdefaults__ = fn.__kwdefaults__
        clone.__dict__.update(fn.__dict__)

        private = fn.__name__.startswith("_")

        def dispatch(args, kwargs, _clone=clone, _name=dotted, _private=private):
            # A private helper counts when student code calls it, not when coursekit's own
            # allowed functions do (frame 0 is this, 1 the guarded function, 2 its caller).
            if not _paused() and not (_private and sys._getframe(2).f_code.co_filename
                                      .startswith(_PACKAGE)):
                announce(_name)
            return _clone(*args, **kwargs)

        code = _trampoline_code(len(fn.__code__.co_freevars), dispatch, fn.__name__,
                                fn.__qualname__)
        fn.__code__ = code
        installed[fn] = code
    return installed


# ----------------------------------------------------------------------------------------------
# What the worker calls
# ----------------------------------------------------------------------------------------------
class _Harness:
    """The state of the harness in one kernel (held by closures, not by student-visible names)."""

    def __init__(self, guards: list[str], views: dict[str, str]):
        from IPython import get_ipython

        shell = get_ipython()
        publish = shell.display_pub.publish if shell is not None else None
        self.publish = publish
        self.sent: set[str] = set()
        # the channel the announcements take: a submission that reroutes it is tampering
        session = getattr(shell.display_pub, "session", None) if shell is not None else None
        self.channel = [(session, type(session).send)] if session is not None else []

        def announce(name, _publish=publish, _sent=self.sent):
            if name in _sent:
                return
            _sent.add(name)
            if _publish is not None:
                _publish({MIME_CALL: {"call": name}})

        install_views(views)
        self.printed = _count_output()
        self.installed = install_guards(guards, announce)
        # where each guarded function lives: a reloaded module would hold fresh, unguarded ones
        self.places = [(sys.modules[fn.__module__].__dict__, fn.__name__, fn)
                       for fn in self.installed
                       if sys.modules[fn.__module__].__dict__.get(fn.__name__) is fn]

    def intact(self) -> bool:
        return all(fn.__code__ is code for fn, code in self.installed.items()) and \
            all(namespace.get(name) is fn for namespace, name, fn in self.places) and \
            all("send" not in vars(session) and type(session).send is send
                for session, send in self.channel)


def _count_output() -> list[int]:
    """Count the characters the kernel sends out on stdout and stderr, here: a flood of output
    can be lost on its way out (a message of 50 MB may not fit in the kernel's memory limit),
    and the grader still says how much was printed. ipykernel's streams hand their text over
    in ``_flush_buffers`` (IPython puts its own ``write`` on each stream around every cell, so
    ``write`` cannot be counted); on a kernel without it nothing is counted here."""
    printed = [0]
    for cls in {type(sys.stdout), type(sys.stderr)}:
        flush_buffers = getattr(cls, "_flush_buffers", None)
        if flush_buffers is None:
            continue

        def counting(self, _flush_buffers=flush_buffers):
            for parent, data in _flush_buffers(self):
                printed[0] += len(data) if isinstance(data, str) else 0
                yield parent, data

        cls._flush_buffers = counting
    return printed


class _ViewFinder:
    """Serves ``coursekit.labs.*`` from the sandbox's views (imported when first used)."""

    def __init__(self, views: dict[str, str]):
        self.views = dict(views)

    def find_spec(self, name, path=None, target=None):
        import importlib.util

        if name not in self.views:
            return None
        return importlib.util.spec_from_loader(name, self, origin=f"<{name} in the sandbox>",
                                               is_package=name == "coursekit.labs")

    def create_module(self, spec):
        return None

    def exec_module(self, module):
        module.__file__ = module.__spec__.origin
        exec(compile(self.views[module.__name__], module.__file__, "exec"), module.__dict__)


def install_views(views: dict[str, str]) -> None:
    """Make ``import coursekit.labs.X`` load the sandbox's view of lab module X."""
    for name in views:
        sys.modules.pop(name, None)
    sys.meta_path.insert(0, _ViewFinder(views))


_entry = None  # (begin, case) once installed


def install(guards: list[str], views: dict[str, str]) -> None:
    """Set up the harness: the lab views, the guards and the two entry points the worker calls
    next (:func:`begin` before every cell and check, :func:`case` for a check)."""
    global _entry
    harness = _Harness(guards, views)

    def begin():
        harness.sent.clear()  # the next cell or check announces its calls afresh

    def collect():
        # the calls of the cell just run, again, after all its output: announcements lost in
        # a flood of output are still counted
        publish = harness.publish
        if publish is not None:
            publish({MIME_CALL: {"calls": sorted(harness.sent), "printed": harness.printed[0]}})

    def case(namespace, request_json, nonce):
        _run_case(harness, namespace, request_json, nonce)

    _entry = (begin, case, collect)


def begin() -> None:
    _entry[0]()


def collect() -> None:
    _entry[2]()


def case(namespace: dict, request_json: str, nonce: str) -> None:
    _entry[1](namespace, request_json, nonce)


def _lab_harness(name: str | None):
    """The lab's own caller of a function answer (``module:function`` of a lab view, named by
    the grader's request, :attr:`coursekit.checking.Question.harness`), or None."""
    if not name:
        return None
    import importlib

    module, _, attr = name.partition(":")
    if not module.startswith("coursekit.labs."):
        raise ValueError(f"not a lab harness: {name!r}")
    return getattr(importlib.import_module(module), attr)


def _run_case(harness, namespace: dict, request_json: str, nonce: str) -> None:
    from IPython.display import display

    from coursekit.checking import (AnswerTypeError, Case, EncodeError, changed_arguments,
                                    encode, student_traceback)

    request = json.loads(request_json)
    reply = {"nonce": nonce, "status": "ok"}
    name = request["name"]
    try:
        if name not in namespace:
            reply.update(status="missing", message=f"{name} is not defined.")
        else:
            target = namespace[name]
            if request["kind"] == "function":
                if not callable(target):
                    raise TypeError(f"{name} is a {type(target).__name__}, not a function")
                with _Pause():
                    case = Case.from_data(request["case"])
                    before = copy.deepcopy(case.args) if request.get("untouched") else None
                    call = _lab_harness(request.get("harness"))
                target = call(target, *case.args, **case.kwargs) if call else \
                    target(*case.args, **case.kwargs)
                if before is not None:
                    with _Pause():
                        reply["changed"] = changed_arguments(before, case.args)
            with _Pause():
                reply["result"] = encode(target)
    except NotImplementedError:
        reply.update(status="not implemented", message=f"{name} is not implemented yet.")
    except EncodeError as exc:
        reply.update(status="error", message=f"{name} returned {exc}, which the grader "
                     "cannot read: return numbers, numpy arrays or the object the lab asks for.",
                     what=str(exc)[:300])
    except AnswerTypeError as exc:  # the lab harness's check of what the answer returned
        reply.update(status="wrong type", message=str(exc)[:2000])
    except BaseException as exc:  # noqa: BLE001 - SystemExit and KeyboardInterrupt too
        reply.update(status="error", message=student_traceback(exc)[-2000:])
    reply["calls"] = sorted(harness.sent)  # the same calls, as this process saw them
    if not harness.intact():
        reply["tampered"] = "a guarded coursekit function or the harness's channel was changed"
    with _Pause():
        display({MIME_RESULT: reply}, raw=True)

