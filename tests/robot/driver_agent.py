"""A stand-in agent for the driver's tests: no JAX, just a DriverLink and a 30 ms command loop.

    python tests/robot/driver_agent.py PORT MODEL MODE DRIVE_S [HANG_S]

It starts the driver, drives (0.2, −0.2) m/s every 30 ms for DRIVE_S seconds, then by MODE:
`hang` hangs for HANG_S s in native code with the GIL held, `kill` keeps driving until the test
kills it, `close` closes the link. Each step is a JSON line on stdout.

The hang is libc's `usleep` called through `ctypes.PyDLL`: unlike `ctypes.CDLL`, whose calls
release the GIL, a PyDLL call keeps it for its whole length, as a C extension stuck in a loop
would. A ticker thread stamps the time every millisecond; the stamps that fall inside the hang
say whether any Python thread of this process ran then (with the GIL held, none can). Only the
hang's interior counts (`ticks_inside`, its first and last 50 ms left out): a tick the ticker
took just before `usleep` was entered, or just after it returned (the interpreter hands the GIL
over between any two bytecodes, and on a loaded machine that moment can fall either side of the
call), is no sign of a released GIL.
"""

import ctypes
import json
import sys
import threading
import time

from curio.robot import driver, oi

EDGE_S = 0.05  # the hang's first and last 50 ms, where a tick is no sign of a released GIL


def say(**kw):
    print(json.dumps(kw), flush=True)


def main():
    port, model, mode, drive_s = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    hang_s = float(sys.argv[5]) if len(sys.argv) > 5 else 0.5
    link = driver.DriverLink(port, oi.MODELS[model]).open()
    ticks = []

    def tick():
        while True:
            ticks.append(time.monotonic())
            time.sleep(0.001)

    threading.Thread(target=tick, daemon=True).start()
    say(driver_pid=link.pid)
    end = time.monotonic() + drive_s
    while time.monotonic() < end:
        link.drive(0.2, -0.2)
        time.sleep(0.03)
    if mode == "kill":
        say(driving=time.monotonic())
        while True:
            link.drive(0.2, -0.2)
            time.sleep(0.03)
    if mode == "hang":
        usleep = ctypes.PyDLL(None).usleep
        usleep.argtypes = [ctypes.c_uint]
        t = time.monotonic()
        usleep(int(hang_s * 1e6))  # the GIL held throughout
        back = time.monotonic()
        inside = [s for s in list(ticks) if t + EDGE_S < s < back - EDGE_S]
        say(hang=t, back=back, ticks_inside=len(inside), ticks_before=len(ticks))
        time.sleep(0.3)  # let the driver's status reach us
        say(stops=link.stops, holding=link.holding)
    link.close()
    say(closed=time.monotonic())


if __name__ == "__main__":
    main()
