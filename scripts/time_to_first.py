"""Seconds from starting a command until a marker first appears in its output (issue 19, item 4).

`make demo` reaching its first chunk, or `curio robot` its first cycle, is what a user waits
for after typing the command: this starts the command, reads its stdout and stderr together,
prints the seconds until `--marker` appears, and stops the command there (SIGTERM, which
`curio robot` answers by stopping the wheels).

Usage (an empty cache directory, then the same again, gives the cold and the warm figure):
  python scripts/time_to_first.py --marker "1/17 chunks" -- \\
      curio surprise --config surprise_pen --seeds 4 --out /tmp/demo --overwrite
  python scripts/time_to_first.py --marker "running for" -- \\
      curio robot --port fake --duration 3 --out /tmp/robot --overwrite
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import subprocess
import sys
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--marker", required=True, help="the text whose first appearance is timed")
    p.add_argument("--timeout", type=float, default=600.0, help="give up after this many s")
    p.add_argument("command", nargs=argparse.REMAINDER, help="-- then the command to time")
    args = p.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        p.error("give the command to time after --")
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    print(f"command: {shlex.join(command)}")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    start = time.monotonic()
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    seen, found = b"", None
    while time.monotonic() - start < args.timeout:
        chunk = proc.stdout.read1(4096)
        if not chunk:
            break
        seen = (seen + chunk)[-65536:]
        if args.marker.encode() in seen:
            found = time.monotonic() - start
            break
    proc.terminate()
    proc.wait()
    if found is None:
        print(f"{args.marker!r} did not appear (the command's last output below)")
        print(seen.decode(errors="replace")[-2000:])
        return 1
    print(f"{args.marker!r} after {found:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
