"""Start-up for ``python -m plannable_metaworld``.

Order matters: ``MUJOCO_GL`` is set (default "egl") before mujoco is imported,
and stdout is taken over for frames before anything can print. Python's
``sys.stdout`` and the process-level fd 1 both go to stderr from then on, so a
stray print from Python or from C (MuJoCo, EGL) cannot corrupt the stream.

If a required package (numpy, msgpack, mujoco, gymnasium, metaworld) is
missing, the worker reads the first request, answers it with an ``"import"``
error and exits with status 3. That reply is hand-built msgpack
(:func:`framing.import_error_payload`), so it works without msgpack installed.
"""

from __future__ import annotations

import os
import sys
from typing import BinaryIO

from .framing import import_error_payload, read_frame, write_frame


def _report_import_error(inp: BinaryIO, out: BinaryIO, error: ImportError) -> int:
    """Answer the first request with the import error; return exit status 3."""
    package = (error.name or "a required package").split(".")[0]
    message = f"{package} is not installed in {sys.prefix} ({error}); run `make setup`"
    print(f"plannable_metaworld: {message}", file=sys.stderr)
    try:
        if read_frame(inp) is not None:
            write_frame(out, import_error_payload(message))
    except EOFError:
        pass
    return 3


def main() -> int:
    """Run the worker; return its exit status."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    inp = sys.stdin.buffer
    try:
        from .server import Server
    except ImportError as e:
        return _report_import_error(inp, out, e)
    return Server(inp, out).serve()


if __name__ == "__main__":
    sys.exit(main())
