"""Judging trained nets: untrusted data, decoded and evaluated only in a child process.

A value answer that is a trained net (a DeepTraffic ``Agent``, a driving ``Policy``) comes back
from the kernel as plain data: a config and arrays. Decoding it builds a network whose size the
student chose, and judging it drives that network for minutes. Neither happens in the grader's
process: :func:`judge_nets` starts ``python -m coursekit.grading.nets`` with the answer on its
stdin, under a memory limit (``GradeOptions.memory``) and a CPU and wall-clock limit (what is
left of ``GradeOptions.timeout``). The child first checks the net's size against its config
(``coursekit.deeptraffic.agent.agent_from_data``, ``coursekit.driving.agents.policy_from_data``:
capped with a clear message before anything is built), then runs the question's judge. The
answer travels once, however many cases judge it.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys

from coursekit.checking import Outcome
from coursekit.grading.sandbox import DEEPTRAFFIC_ENGINE

__all__ = ["NET_MARKERS", "judge_nets", "needs_child"]

NET_MARKERS = ("__deeptraffic_agent__", "__driving_policy__")


def needs_child(result) -> bool:
    """True if a (still encoded) answer holds a trained net."""
    return isinstance(result, dict) and any(m in result for m in NET_MARKERS)


def _limits(memory_mb: int, cpu_seconds: int):
    def apply():
        mb = 1024 * 1024
        resource.setrlimit(resource.RLIMIT_AS, (memory_mb * mb, memory_mb * mb))
        resource.setrlimit(resource.RLIMIT_CPU, (cpu_seconds, cpu_seconds))
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    return apply


def judge_nets(lab_path: str, jobs, options, timeout: float) -> dict[int, Outcome]:
    """Judge each ``(encoded answer, [(qid, case data, key), ...])`` in one child process;
    returns ``key -> Outcome``. A child that runs out of memory or time fails its cases with
    a message saying so."""
    request = json.dumps({"lab": lab_path, "jobs": jobs}).encode()
    keys = [(qid, key) for _, items in jobs for qid, _, key in items]
    cmd = [sys.executable, "-m", "coursekit.grading.nets"]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True,
                            env=os.environ | DEEPTRAFFIC_ENGINE,
                            preexec_fn=_limits(options.memory, int(timeout) + 1))
    try:
        stdout, stderr = proc.communicate(request, timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return {key: Outcome(False, f"Judging the trained net took longer than the {timeout:.0f} s "
                             "left for this submission, so it was stopped.") for _, key in keys}
    try:
        out = {int(k): Outcome(**v) for k, v in json.loads(stdout.decode().splitlines()[-1]).items()}
    except (ValueError, IndexError, TypeError):
        tail = stderr.decode("utf-8", "replace").strip().splitlines()[-1:] or ["no output"]
        why = ("it ran out of memory (limit " f"{options.memory} MB)" if "MemoryError" in tail[0]
               or proc.returncode in (-9,) else f"it stopped: {tail[0][:200]}")
        out = {key: Outcome(False, f"The trained net could not be judged: {why}.")
               for _, key in keys}
    return out


def _main() -> int:
    from coursekit.checking import Case, decode
    from coursekit.grading.assemble import load_lab

    request = json.loads(sys.stdin.buffer.read())
    _, lab = load_lab(request["lab"])
    results = {}
    for encoded, items in request["jobs"]:
        try:
            answer, problem = decode(encoded), None
        except Exception as exc:  # noqa: BLE001 - a net that is not what it claims
            answer, problem = None, f"The trained net was refused: {exc}"
        for qid, case_data, key in items:
            case = Case.from_data(case_data)
            if problem:
                outcome = Outcome(False, problem, case.description)
            else:
                try:
                    outcome = lab[qid].judge_answer(case, answer)
                except Exception as exc:  # noqa: BLE001
                    outcome = Outcome(False, f"The trained net could not be judged: "
                                      f"{type(exc).__name__}: {str(exc)[:200]}", case.description)
            results[key] = {"passed": outcome.passed, "message": outcome.message,
                            "description": outcome.description}
    sys.stdout.write(json.dumps(results) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(_main())
