"""The robot shell: the impure code that runs curio's jitted agent on an iRobot Create.

It moves bytes and frames into and out of `agent.act` on a 30 ms clock, and knows nothing of how
a learner learns. Modules (imported on use, so that `import curio.robot` stays light):

- `types`: the records that pass between the shell's threads (`SensorFrame`, `Frame`, `LinkStats`).
- `oi`: the Open Interface as pure functions on bytes: command encoders, the sensor packet table,
  the stream parser, sensor values to an observation.
- `link`: the serial link (pyserial): a reader thread, whole writes under a lock, reconnection.
- `driver`: the driver process that owns the link and stops the wheels when the agent's
  commands stop coming (a dead or hung agent), and `DriverLink`, the agent's end of it.
- `camera`: the webcam grabber thread that always holds the newest frame.
- `loop`: the 30 ms loop with its watchdog.
- `fake`: a fake Create that speaks the Open Interface byte for byte on a pseudo-terminal.
- `view`: the live terminal view of a run.
- `session`: a robot run (its config, faults, output directory and metrics), which the
  `curio robot` command (`curio.cli.robot`) starts.
"""
