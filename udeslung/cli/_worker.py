"""A step worker of `udeslung reproduce --jobs N`: one long-lived process that runs
study steps one after another, each in this process, as the one-job runner does.

Started as `python -m udeslung.cli._worker`. It reads one JSON request per line on
stdin, `{"argv": [...], "log": PATH}`, runs the step with its file descriptors 1 and 2
redirected to `PATH`, and answers `{"code": EXIT_STATUS}` on a private copy of the
stdout it was started with (anything else it prints goes to its stderr). It stops at
the end of its input.

`udeslung` steps run in this process, so the steps that one worker runs share its
imports and JAX's in-memory caches (the small eager-op compilations every step
otherwise repeats); `python SCRIPT` steps run as their own processes, with the log as
their output.
"""

import json
import os
import sys
import traceback


def _run_logged(argv, log_path) -> int:
    from .cmd_reproduce import _run_here

    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(log_path, "w") as log:
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
        try:
            return _run_here(argv)
        except KeyboardInterrupt:
            raise
        except BaseException:  # a step must not take the worker down with it
            traceback.print_exc()
            return 1
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def _die_with_parent() -> None:
    """On Linux, have the kernel kill this worker when the `reproduce` process that
    started it dies (SIGKILL included), so that no step goes on writing after it."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the parent died before the request took hold
        os._exit(1)


def main() -> None:
    _die_with_parent()
    answers = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # stray output must not reach the answer channel
    for line in sys.stdin:
        req = json.loads(line)
        code = _run_logged(req["argv"], req["log"])
        answers.write(json.dumps({"code": int(code)}) + "\n")


if __name__ == "__main__":
    main()
