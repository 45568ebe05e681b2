"""Worker of tests/test_fuzz.py: runs many symctl commands in one process.

Usage: ``python tests/fuzz_cli.py JOBS.json``, where the file holds a list of
``{"id": ..., "args": [...], "stdin": optional text}``.  Each job runs the
real click group in this process (``click.testing.CliRunner``) and prints one
JSON line ``{"id", "code", "seconds" (CPU), "out"}`` as soon as it ends (so that a
crash or a hang names the job that caused it: the parent sees which job
started last).  Not a test module (pytest collects ``test_*.py`` only).
"""

from __future__ import annotations

import json
import os
import sys
import time


def main(path):
    os.environ.pop("SYMCTL_DEBUG", None)  # internal errors must show as exit 4
    from click.testing import CliRunner

    from symctl.cli.main import cli

    with open(path) as f:
        jobs = json.load(f)
    runner = CliRunner()
    for job in jobs:
        print(json.dumps({"start": job["id"]}), flush=True)
        # (CPU time of this process, threads included: a loaded machine
        # stretches wall time, not the work a command does)
        t = time.process_time()
        r = runner.invoke(cli, job["args"], input=job.get("stdin"), catch_exceptions=True)
        dt = time.process_time() - t
        code = r.exit_code
        if r.exception is not None and not isinstance(r.exception, SystemExit):
            code = 4  # an exception escaped the command's error handling
        tail = (r.output or "").strip().splitlines()[-1:] if code not in (0, 1) else []
        print(json.dumps({"id": job["id"], "code": code, "seconds": dt,
                          "out": tail[0][:300] if tail else ""}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1])
