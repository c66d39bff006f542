"""Helpers shared by the test modules (pytest puts tests/ on sys.path)."""

import ast
import contextlib
import locale
import os
import re
import signal
import subprocess
import sys
import tempfile
import traceback
import warnings
from pathlib import Path


def set_toml(text: str, section: str, key: str, value: str | None) -> str:
    """Set ``key = value`` (a TOML literal) in ``[section]`` ("" = top level) of a TOML
    text, replacing the existing line or inserting it after the header; None deletes."""
    lines = text.splitlines()
    header = re.compile(r"^\s*\[")
    if section:
        starts = [i for i, ln in enumerate(lines) if re.match(rf"^\s*\[{re.escape(section)}\]", ln)]
        if not starts:
            return text + f"\n[{section}]\n{key} = {value}\n"
        start = starts[0] + 1
    else:
        start = 0
    stop = next((i for i in range(start, len(lines)) if header.match(lines[i])), len(lines))
    for i in range(start, stop):
        if re.match(rf"^\s*{re.escape(key)}\s*=", lines[i]):
            if value is None:
                del lines[i]
            else:
                lines[i] = f"{key} = {value}"
            return "\n".join(lines) + "\n"
    assert value is not None, f"{section}.{key} not found to delete"
    lines.insert(start, f"{key} = {value}")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- the CLI in this process
#
# `run_cli(args)` is `subprocess.run(["hsmc", *args], capture_output=True, text=True)` without
# the ~2 s a new interpreter pays (importing numba, scipy, pinocchio; loading numba's cached
# kernels).  It calls the console script's entry point (hsmc.cli:main, pyproject.toml
# [project.scripts]) with sys.argv set, and gives it what a fresh process would have:
#
# * stdout and stderr captured at the file descriptors (fd 1 and 2 go to temporary files,
#   sys.stdout/sys.stderr write to them), so output of C code (urdfdom, MuJoCo) is seen as
#   a subprocess's pipe would see it; neither is a terminal;
# * the CLI's rich Consoles built afresh for the call, by evaluating the module-level
#   ``X = Console(...)`` assignments of src/hsmc/cli.py with the call's environment and
#   streams: COLUMNS, NO_COLOR and isatty() are read as a new process would read them;
# * warnings as a new interpreter shows them: its default filters, printed to stderr
#   (pytest's per-test filters and its recording of warnings do not apply);
# * ``env`` replaces os.environ for the call (subprocess semantics); ``cwd`` is chdir'd to;
# * hsmc.cli's module state (_INTERRUPT_SAID) starts empty; sys.argv[0] is the console script
#   and __main__ looks like one (click names the program after it: "Usage: hsmc ...").
#
# Everything is put back afterwards, also when the call fails: os.environ, the working
# directory, sys.argv/stdout/stderr, the file descriptors, every signal handler (the CLI
# installs SIGINT/SIGTERM handlers and may ignore both), the warnings filters and
# showwarning, matplotlib's rcParams, the Consoles.  SystemExit is the return code; any
# other exception is return code 1 with its traceback on stderr, as the interpreter does.
# ``timeout`` cannot stop a call in this process: past it, faulthandler prints every
# thread's stack to the test's stderr and ends the (xdist worker) process, as a hang must
# not pass.  What only a new process can show (signals, concurrent processes, exit of the
# interpreter, nothing printed at import) stays a subprocess.

SCRIPT = Path(sys.executable).parent / "hsmc"  # the console script (sys.argv[0] of a real run)
_PYTHON_M = [sys.executable, "-m", "hsmc.cli"]
_FRESH_FILTERS = None
_MISSING = object()
_CONSOLE_EXPRS = None


def _fresh_filters() -> list:
    """warnings.filters of a new interpreter (started once, with this environment)."""
    global _FRESH_FILTERS
    if _FRESH_FILTERS is None:
        code = ("import warnings; p = lambda r: (r.pattern, r.flags) if hasattr(r, 'pattern') else r; print(repr([(a, "
                "p(m), c.__module__, c.__qualname__, p(mod), ln) for a, m, c, mod, ln in warnings.filters]))")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
        import builtins
        filters = []
        for action, msg, cmod, cname, mod, lineno in ast.literal_eval(out):
            cat = getattr(builtins, cname) if cmod == "builtins" else warnings._getcategory(f"{cmod}.{cname}")
            msg, mod = (re.compile(*x) if isinstance(x, tuple) else x for x in (msg, mod))  # a pattern, a str or None
            filters.append((action, msg, cat, mod, lineno))
        _FRESH_FILTERS = filters
    return _FRESH_FILTERS


def _show_warning_message(msg):  # warnings._showwarnmsg_impl of a new interpreter (pytest replaces it)
    file = msg.file if msg.file is not None else sys.stderr
    if file is None:
        return
    try:
        file.write(warnings._formatwarnmsg(msg))
    except OSError:
        pass


def _console_exprs(cli) -> dict:
    """{name: compiled expression} of cli.py's module-level ``name = Console(...)``."""
    global _CONSOLE_EXPRS
    if _CONSOLE_EXPRS is None:
        tree = ast.parse(Path(cli.__file__).read_text(encoding="utf-8"))
        found = {}
        for node in tree.body:
            if (isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
                    and isinstance(node.value, ast.Call) and isinstance(node.value.func, ast.Name)
                    and node.value.func.id == "Console"):
                found[node.targets[0].id] = compile(ast.Expression(node.value), cli.__file__, "eval")
        assert found, "no module-level Console(...) in hsmc/cli.py: update tests/helpers.run_cli"
        _CONSOLE_EXPRS = found
    return _CONSOLE_EXPRS


@contextlib.contextmanager
def _saved_signals():
    """The signal handlers and sys.unraisablehook (main() quiets a dropped Ctrl-C's report)."""
    saved = {}
    for s in signal.valid_signals():
        try:
            saved[s] = signal.getsignal(s)
        except (OSError, ValueError):
            pass
    hook = sys.unraisablehook
    try:
        yield
    finally:
        sys.unraisablehook = hook
        for s, h in saved.items():
            if h is not None and signal.getsignal(s) is not h:
                signal.signal(s, h)


@contextlib.contextmanager
def _fresh_warnings():
    with warnings.catch_warnings():
        warnings.filters[:] = _fresh_filters()
        warnings._filters_mutated()
        warnings.showwarning = warnings._showwarning_orig
        warnings._showwarnmsg_impl = _show_warning_message
        yield


@contextlib.contextmanager
def _environment(env, cwd):
    saved_env, saved_cwd = dict(os.environ), os.getcwd()
    try:
        if env is not None:
            os.environ.clear()
            os.environ.update({str(k): str(v) for k, v in env.items()})
        if cwd is not None:
            os.chdir(cwd)
        yield
    finally:
        os.chdir(saved_cwd)
        if dict(os.environ) != saved_env:
            os.environ.clear()
            os.environ.update(saved_env)


@contextlib.contextmanager
def _matplotlib_rc():
    mpl = sys.modules.get("matplotlib")
    if mpl is None:  # a call that imports it gets its defaults anyway
        yield
        return
    with mpl.rc_context():
        mpl.rc_file_defaults()
        yield


def _flush_c_stdio():
    try:
        import ctypes
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # pragma: no cover - no libc to ask
        pass


@contextlib.contextmanager
def _captured_fds(timeout):
    """fd 1 and 2 (and sys.stdout/stderr on them) into temporary files; yields a dict that
    gets "stdout" and "stderr" (text) on exit."""
    encoding = locale.getpreferredencoding(False)
    got = {}
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    _flush_c_stdio()
    saved_streams = sys.stdout, sys.stderr
    saved_fds = os.dup(1), os.dup(2)
    files = tempfile.TemporaryFile(), tempfile.TemporaryFile()
    try:
        os.dup2(files[0].fileno(), 1)
        os.dup2(files[1].fileno(), 2)
        sys.stdout = open(1, "w", encoding=encoding, closefd=False)
        sys.stderr = open(2, "w", encoding=encoding, errors="backslashreplace", closefd=False, buffering=1)
        if timeout is not None:
            import faulthandler
            faulthandler.dump_traceback_later(timeout, exit=True, file=saved_fds[1])
        try:
            yield got
        finally:
            if timeout is not None:
                faulthandler.cancel_dump_traceback_later()
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(Exception):
                    stream.flush()
                    stream.close()
            _flush_c_stdio()  # what C code printf'd: a new process's exit flushes it into the pipe
    finally:
        sys.stdout, sys.stderr = saved_streams
        os.dup2(saved_fds[0], 1)
        os.dup2(saved_fds[1], 2)
        for fd in saved_fds:
            os.close(fd)
        for key, fh in zip(("stdout", "stderr"), files):
            fh.seek(0)
            got[key] = fh.read().decode(encoding).replace("\r\n", "\n").replace("\r", "\n")  # text=True
            fh.close()


def cli_args(cmd) -> list:
    """The arguments after the program of a subprocess command line of hsmc (the console
    script or ``python -m hsmc.cli``)."""
    cmd = [str(c) for c in cmd]
    if cmd[:3] == _PYTHON_M:
        return cmd[3:]
    assert cmd and Path(cmd[0]).name == "hsmc", cmd
    return cmd[1:]


def run_cli(args, cwd=None, env=None, timeout=None) -> subprocess.CompletedProcess:
    """``hsmc ARGS`` in this process, as subprocess.run(..., capture_output=True, text=True)
    would report it (see above)."""
    from hsmc import cli

    args = [str(a) for a in args]
    consoles = {name: getattr(cli, name) for name in _console_exprs(cli)}
    said = list(cli._INTERRUPT_SAID)
    saved_argv = sys.argv
    main_module = sys.modules["__main__"]  # click names the program after it: "hsmc", not "python -m pytest"
    saved_package = main_module.__dict__.get("__package__", _MISSING)
    code = None
    with _environment(env, cwd), _saved_signals(), _fresh_warnings(), _matplotlib_rc(), \
            _captured_fds(timeout) as got:
        try:
            sys.argv = [str(SCRIPT), *args]
            main_module.__package__ = None  # a console script's __main__
            cli._INTERRUPT_SAID.clear()
            for name, expr in _console_exprs(cli).items():
                setattr(cli, name, eval(expr, vars(cli)))
            try:
                cli.main()
                code = 0
            except SystemExit as exc:
                if exc.code is None:
                    code = 0
                elif isinstance(exc.code, int):
                    code = exc.code
                else:  # the interpreter prints a non-int exit code and exits 1
                    print(exc.code, file=sys.stderr)
                    code = 1
            except BaseException:  # noqa: BLE001 - a crash: exit 1 and its traceback, as the interpreter
                traceback.print_exc(file=sys.stderr)
                code = 1
        finally:
            sys.argv = saved_argv
            if saved_package is _MISSING:
                main_module.__dict__.pop("__package__", None)
            else:
                main_module.__package__ = saved_package
            for name, console in consoles.items():
                setattr(cli, name, console)
            cli._INTERRUPT_SAID[:] = said
    return subprocess.CompletedProcess([str(SCRIPT), *args], code, got["stdout"], got["stderr"])
