"""Ctrl-C: every long ``rabrl`` command, interrupted at a random moment, exits with status 130
and one ``rabrl: interrupted`` line (never a crash such as SIGSEGV, 139, or a traceback).

The command runs as a process (``python -m rabrl_jax.cli``); SIGINT is sent a random time
after its first progress note on stderr, i.e. once ``rabrl`` itself runs (a Ctrl-C during
Python's own start-up, before any ``rabrl`` code, is Python's default).
"""

import os
import random
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rabrl_jax import cli

INTERRUPTED_STATUS = 130
ROOT = Path(__file__).resolve().parents[1]
YARD = str(ROOT / "examples" / "yard")
DEMO = str(ROOT / "examples" / "yard" / "drive_east_north.csv")

LONG_COMMANDS = {
    "query": ["query", YARD, "--top", "1", "--figure", "q.png"],
    "check": ["check", YARD, "--path", DEMO],
    "fit": ["fit", YARD, "--out", "fit"],
    "plan-cvar": ["plan", YARD, "--start", "9,19", "--goal", "9,0", "--risk", "cvar"],
    "sweep": ["sweep", YARD, "--betas", "0.1,0.3", "--epsilons", "0,0.1", "--out", "sw"],
    "example": ["example"],
}


_RUN_WITH_PYTHONS_HANDLER = (
    "import runpy, signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "runpy.run_module('rabrl_jax.cli', run_name='__main__', alter_sys=True)"
)
"""``python -c`` code that installs Python's SIGINT handler, as a Python started from a
terminal has, then runs ``python -m rabrl_jax.cli``: whatever disposition pytest was started
with (a background job of a non-interactive shell ignores SIGINT, and its children inherit
that). Set in the child itself: a ``preexec_fn`` would fork the multithreaded test process."""


def _start(argv, cwd, ignore_sigint: bool = False):
    """Start ``rabrl argv``; with ``ignore_sigint``, as ``cmd &`` in a shell script does: the
    shell ignores SIGINT, says ``ignoring`` on stderr and ``exec``s it, so it is ignored from
    the process's first instruction."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    if ignore_sigint:
        script = 'trap "" INT; echo ignoring >&2; exec "$0" "$@"'
        cmd = ["sh", "-c", script, sys.executable, "-m", "rabrl_jax.cli"]
    else:
        cmd = [sys.executable, "-X", "faulthandler", "-c", _RUN_WITH_PYTHONS_HANDLER]
    return subprocess.Popen(
        [*cmd, *argv],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def interrupt(argv, delay: float, cwd) -> tuple[int | None, str]:
    """Run ``rabrl argv``, send SIGINT ``delay`` s after its first stderr line; returns
    ``(exit status, stderr)``, or ``(None, stderr)`` when it finished before the signal."""
    proc = _start(argv, cwd)
    try:
        first = proc.stderr.readline()  # the first progress note: rabrl's code runs
        time.sleep(delay)
    except BaseException:
        proc.kill()
        raise
    if proc.poll() is not None:
        return None, first + proc.communicate()[1]
    err = _sigint(proc)
    return proc.returncode, first + err


def _sigint(proc, sig=signal.SIGINT) -> str:
    """Send ``sig`` (SIGINT) to ``proc`` and wait for it to end (killed after 60 s); returns
    its stderr."""
    try:
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return err


def _hang_report(proc) -> str:
    """What a process that did not end after SIGINT is doing: its signal masks
    (``/proc/PID/status``), each thread's name, state and kernel wait channel, then whether a
    second SIGINT ends it (the watchdog's "second Ctrl-C")."""
    lines = []
    try:
        status = Path(f"/proc/{proc.pid}/status").read_text().splitlines()
        lines += [line for line in status if line.startswith(("Sig", "Shd", "State"))]
        ignored = [int(line.split()[1], 16) for line in status if line.startswith("SigIgn")]
        if ignored and ignored[0] >> (signal.SIGINT - 1) & 1:
            lines.append("SIGINT is ignored (a disposition inherited from the parent)")
        for task in sorted(Path(f"/proc/{proc.pid}/task").iterdir()):
            comm = (task / "comm").read_text().strip()
            state = (task / "stat").read_text().rsplit(")", 1)[1].split()[0]
            lines.append(f"thread {task.name} {comm} {state} {(task / 'wchan').read_text()}")
    except OSError as error:  # not Linux, or the process just ended
        lines.append(f"/proc unreadable: {error}")
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=5)
        lines.append(f"a second SIGINT ended it: status {proc.returncode}, stderr {err!r}")
    except subprocess.TimeoutExpired:
        lines.append("a second SIGINT did not end it either")
    return "; ".join(lines)


def _assert_interrupted(rc, err, what):
    assert rc == 130, f"{what}: exit status {rc}\n{err}"
    assert err.rstrip().endswith("rabrl: interrupted"), f"{what}:\n{err}"
    assert "Traceback" not in err and "Fatal Python error" not in err, f"{what}:\n{err}"


def interrupt_at_random_moments(name: str, runs: int, span: float, tmp_path) -> None:
    """``rabrl name`` interrupted ``runs`` times, each a random time in ``[0, span)`` s after
    its first stderr line (seeded by the name). Each run ends interrupted (130 and the message)
    or, where the signal came once the command had finished (it then ignores SIGINT until it
    exits), with status 0; never a crash. When no run was interrupted (a fast command: a warm
    ``rabrl check`` ends 0.15 s after its first line), up to three more are, 0.05 s and then at
    once after the first line, and one of them must end interrupted."""
    rng = random.Random(name)
    done = 0
    for _ in range(runs):
        delay = rng.uniform(0.0, span)
        rc, err = interrupt(LONG_COMMANDS[name], delay, tmp_path)
        if rc == 0:  # the signal came after the command's end
            assert "Traceback" not in err and "Fatal Python error" not in err, err
        elif rc is not None:
            _assert_interrupted(rc, err, f"{name} after {delay:.1f} s")
            done += 1
    for delay in (0.05, 0.0, 0.0):
        if done:
            break
        rc, err = interrupt(LONG_COMMANDS[name], delay, tmp_path)
        if rc not in (0, None):
            _assert_interrupted(rc, err, f"{name} after {delay:.2f} s")
            done += 1
        else:
            assert "Traceback" not in err and "Fatal Python error" not in err, err
    assert done, f"{name} ended before SIGINT in every run, even one sent at its first line"


def test_query_interrupted_at_random_moments(tmp_path):
    """One random moment in the default run (each run starts a process that imports JAX:
    2-3 s); every long command, query included, three times with ``-m slow`` (below)."""
    interrupt_at_random_moments("query", 1, 4.0, tmp_path)


@pytest.mark.parametrize("runs", [1, pytest.param(3, marks=pytest.mark.slow)])
def test_interrupt_after_the_last_result_line_is_not_a_signal_death(runs, tmp_path):
    """Once in the default run (a process that imports JAX: about 2 s), three times (a race:
    more chances to hit the window) with ``-m slow``."""
    # Once the results are printed, the process used to finalise the interpreter, which first
    # restores SIGINT's default action: a Ctrl-C in that window killed it by the signal
    # (status -2, no message). Now it ends with os._exit after flushing: 0, or 130 if the
    # signal wins the race.
    statuses = []
    for _ in range(runs):  # the smallest example map: the window after the last line is the same
        proc = _start(["example", "--size", "12"], tmp_path)
        try:
            for line in proc.stdout:
                if line.startswith("mud"):  # the last row of the example's table
                    proc.send_signal(signal.SIGINT)
                    break
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        assert proc.returncode in (0, INTERRUPTED_STATUS), f"exit status {proc.returncode}\n{err}"
        assert "Traceback" not in err, err
        statuses.append(proc.returncode)
    assert statuses


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(LONG_COMMANDS))
def test_every_long_command_interrupted_three_times(name, tmp_path):
    interrupt_at_random_moments(name, 3, 8.0, tmp_path)


def test_watchdog_ends_a_command_that_does_not_unwind(tmp_path):
    """A command that swallows KeyboardInterrupt (or sits in a long C call) is ended by the
    watchdog after the grace period, with status 130."""
    code = (
        "import signal, sys, time\n"
        "from rabrl_jax import cli\n"
        # Python keeps SIGINT ignored when the process inherits it ignored (a test run
        # started in the background by a non-interactive shell): install the handler
        # explicitly, as cli.main does, so the test does not depend on how pytest was started
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "cli.INTERRUPT_GRACE_S = 0.5\n"
        "cli._watch_interrupts()\n"
        "ready = False\n"
        "while True:\n"
        "    try:\n"
        "        if not ready:\n"
        "            print('ready', file=sys.stderr, flush=True)\n"
        "            ready = True\n"
        "        time.sleep(0.05)\n"
        "    except KeyboardInterrupt:\n"
        "        pass\n"
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    proc = subprocess.Popen(
        [sys.executable, "-c", code], env=env, stderr=subprocess.PIPE, text=True, cwd=tmp_path
    )
    try:
        assert proc.stderr.readline().strip() == "ready"
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            pytest.fail(f"no exit 30 s after one SIGINT; {_hang_report(proc)}")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    _assert_interrupted(proc.returncode, err, "watchdog")


def test_interrupt_while_the_command_imports_jax(tmp_path):
    # `import rabrl_jax.cli` loads no JAX (the package's names load on first use), so `rabrl`'s
    # own handler runs ~0.1 s after the process starts, and a Ctrl-C during the seconds of
    # `import jax` that a command then pays is an interrupt like any other: 130 and one line,
    # not Python's KeyboardInterrupt traceback (as when the package imported JAX first).
    # The signal goes before the command's first line (its first progress note comes after
    # `import jax`): with a warm compilation cache the whole fit can end within a second, so a
    # fixed delay may miss the import; a shorter one is tried when the line came first.
    for delay in (0.3, 0.1, 0.0):  # after rabrl's handlers are set (SIGTERM's is the second)
        proc = _start(LONG_COMMANDS["fit"], tmp_path)
        _wait_until_caught(proc, signal.SIGTERM)
        first, _, _ = select.select([proc.stderr], [], [], delay)
        if first:  # the import was over before the signal: not the moment under test
            proc.kill()
            proc.communicate()
            continue
        err = _sigint(proc)
        _assert_interrupted(proc.returncode, err, f"fit {delay} s after the start")
        return
    pytest.fail("fit printed its first line as soon as its handlers were set, before any signal")


def test_a_command_started_with_sigint_ignored_keeps_ignoring_it(tmp_path):
    # a background job of a non-interactive shell starts with SIGINT ignored, so
    # that the Ctrl-C meant for the script's foreground job passes it by: rabrl keeps that
    # disposition, as Python and Unix tools do, and finishes its work
    proc = _start(["show", YARD], tmp_path, ignore_sigint=True)
    try:
        assert proc.stderr.readline().strip() == "ignoring"
        signals = 0
        while proc.poll() is None and signals < 200:
            proc.send_signal(signal.SIGINT)
            signals += 1
            time.sleep(0.05)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, f"status {proc.returncode} after {signals} SIGINTs\n{err}"
    assert signals > 5, "the command ended before it could be signalled"
    assert "interrupted" not in err and "Traceback" not in err, err
    assert out.strip(), "no output"


def _wait_until_caught(proc, sig, timeout: float = 30.0) -> None:
    """Wait until ``proc`` has a handler for ``sig`` (Linux: its ``SigCgt`` mask in
    ``/proc``), so that a signal sent then meets the command's handler, not the default
    action of a process still starting (under load that takes more than a fixed 0.2 s);
    elsewhere wait 0.5 s."""
    status = Path(f"/proc/{proc.pid}/status")
    if not status.exists():
        time.sleep(0.5)
        return
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        for line in status.read_text().splitlines():
            if line.startswith("SigCgt:") and int(line.split()[1], 16) >> (sig - 1) & 1:
                return
        time.sleep(0.005)


def _terminate(proc) -> str:
    """Send SIGTERM to ``proc`` and wait for it to end (killed after 60 s); its stderr."""
    return _sigint(proc, signal.SIGTERM)


def test_sigterm_ends_a_command_as_ctrl_c_does_with_status_143(tmp_path):
    # SIGTERM (kill PID) killed rabrl by the signal: status -15, no word, and a sweep with
    # --store did not say where its finished chunks were; now it unwinds as Ctrl-C does
    argv = [*LONG_COMMANDS["sweep"], "--store", "st"]
    done = False
    for delay in (1.0, 0.3, 0.05, 0.0):
        proc = _start(argv, tmp_path)
        try:
            first = proc.stderr.readline()  # rabrl's code runs, JAX is loaded
            time.sleep(delay)
        except BaseException:
            proc.kill()
            raise
        if proc.poll() is not None:  # finished before the signal
            proc.communicate()
            continue
        t0 = time.monotonic()
        err = first + _terminate(proc)
        took = time.monotonic() - t0
        assert proc.returncode == 143, f"after {delay} s: status {proc.returncode}\n{err}"
        assert err.rstrip().endswith("rabrl: terminated"), err
        assert "Traceback" not in err and "Fatal Python error" not in err, err
        if "the finished chunks are in st" not in err:  # only when stopped while solving,
            # unless the signal came after the solving, or in a long XLA call (a compile on a
            # loaded machine), which the watchdog ends after its grace, with no word more
            assert "100%" in err or took >= 0.9 * cli.INTERRUPT_GRACE_S, f"{took:.1f} s\n{err}"
        done = True
        break
    assert done, "the sweep ended before SIGTERM in every run"
    # during `import jax`, before the command's first line: at once, 143 and one line
    proc = _start(LONG_COMMANDS["fit"], tmp_path)
    _wait_until_caught(proc, signal.SIGTERM)  # rabrl's handler is set: main()'s first act
    ready, _, _ = select.select([proc.stderr], [], [], 0.0)
    err = _terminate(proc)
    if not ready:
        assert proc.returncode == 143, f"status {proc.returncode}\n{err}"
        assert err.strip() == "rabrl: terminated", err


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_while_it_is_being_ignored_ends_as_interrupted(monkeypatch, sig, status):
    """A Ctrl-C (or SIGTERM) that comes while main() sets it to be ignored after the command
    (CPython: "OSError: Signal 2 ignored due to race condition", seen once in CI as a
    traceback after the example's last line) ends the command as the signal would have."""
    ended = []

    def racing(signum, handler):
        raise OSError(f"Signal {int(signum)} ignored due to race condition")

    monkeypatch.setattr(cli.signal, "signal", racing)
    monkeypatch.setattr(cli, "_exit_interrupted", lambda: ended.append(dict(cli._STOP)))
    monkeypatch.setattr(cli, "_STOP", dict(cli._STOP))
    cli._ignore(sig)
    assert [e["status"] for e in ended] == [status]
