"""`rssiloc COMMAND ...` run inside the test process, as a child would run it: for the argument, exit-status and
error-message contracts of the offline commands (estimate, report, join, recover), where starting an interpreter
(numpy, scipy, matplotlib: 1-2 s of CPU) was most of a test's time. Services, which must run as processes over
Zenoh, are never run this way; each command keeps a test through the real console entry (`python -m rssiloc`).

What a child would have of its own, each call gets afresh and gives back: stdout and stderr (text written through
sys.stdout / sys.stderr; the offline commands' libraries write nowhere else), logging (a bare root logger, so that
`setup_logging` puts its handler on this stderr as in a new interpreter, and pytest's handlers back afterwards), the
checkout as working directory and a child's BLAS/OpenMP threads (child_env's OMP_NUM_THREADS: on two shared cores
more threads made a report twice as slow). Exceptions propagate: an uncaught one fails the test with its traceback,
where a child would have exited 1 with it on stderr.
"""

from __future__ import annotations

import contextlib
import io
import logging
import subprocess
from collections.abc import Iterator

from threadpoolctl import threadpool_limits

from rssiloc.services import cli
from tests.support.processes import REPO, child_env


def run_in_process(*argv: str) -> subprocess.CompletedProcess[str]:
    """`rssiloc ARGV...` by its `main(argv)`: exit status, stdout and stderr as `subprocess.run` gives them."""
    out, err = io.StringIO(), io.StringIO()
    threads = int(child_env()["OMP_NUM_THREADS"])
    with (bare_root_logger(), threadpool_limits(threads), contextlib.chdir(REPO), contextlib.redirect_stdout(out),
          contextlib.redirect_stderr(err)):
        try:
            code = cli.main(list(argv))
        except SystemExit as exc:  # argparse's exit (--help, a bad flag), as the interpreter turns it into a status
            code = exit_status(exc, err)
    return subprocess.CompletedProcess(["rssiloc", *argv], code, out.getvalue(), err.getvalue())


def exit_status(exc: SystemExit, stderr: io.StringIO) -> int:
    """The status a process would exit with: None is 0, an int itself, anything else printed and 1."""
    if exc.code is None or isinstance(exc.code, int):
        return exc.code or 0
    print(exc.code, file=stderr)
    return 1


@contextlib.contextmanager
def bare_root_logger() -> Iterator[None]:
    """The root logger as a new interpreter has it (no handlers, WARNING) for the block; then as it was."""
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    for h in handlers:
        root.removeHandler(h)
    root.setLevel(logging.WARNING)
    try:
        yield
    finally:
        for h in root.handlers[:]:  # the command's own (logging.basicConfig's, on the redirected stderr)
            root.removeHandler(h)
            h.close()
        for h in handlers:
            root.addHandler(h)
        root.setLevel(level)
