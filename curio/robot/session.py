"""A robot run: seed A's surprise agent, seed B's curious agent (`agent="rooms"`) or the keyboard
on an iRobot Create, a Create 2, or the fake Create, with its config, its output directory, its
faults and its metrics.

`run(port=..., ...)` is what `curio robot` (`curio.cli.robot`) calls: it starts the fake (for
`port="fake"`), the camera, the driver and the 30 ms loop, and writes the log, the checkpoints
and `metrics.json`. Only the standard library is imported here; the robot shell, JAX and the
agent are imported when a run starts, so the command's argument parsing stays light.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import pathlib
import shutil
import sys
from typing import Any

from curio.interrupts import Interrupts
from curio.robot.faults import FAULT_KINDS

__all__ = [
    "AGENTS",
    "DEFAULT_CONFIG",
    "DEFAULT_CONFIGS",
    "FAULT_KINDS",
    "METRIC_KEYS",
    "SAFETY_KINDS",
    "RobotRunConfig",
    "load_config",
    "parse_config",
    "run",
]

DEFAULT_CONFIG = "configs/robot_create.toml"
AGENTS = ("surprise", "rooms")  # seed A's agent, seed B's
# each agent's config file when none is given
DEFAULT_CONFIGS = {"surprise": DEFAULT_CONFIG, "rooms": "configs/robot_rooms.toml"}
# asked for by name: the OI then drops to Passive (and the wheels are held until acknowledged),
# or the run ends
SAFETY_KINDS = ("cliff", "wheel_drop", "agent_kill")
# the fault kind -> the stop cause it is measured under, from the fault's start (a port outage:
# from the moment the port is back, when the driver's handshake sends the stop)
STOP_CAUSES = {
    "stall": "stale_sensors",
    "disconnect": "port_outage",
    "camera_freeze": "dead_camera",
    "camera_loss": "dead_camera",
    "agent_hang": "agent_hang",
    "cliff": "safety",
    "wheel_drop": "safety",
}
# metrics.json holds exactly these keys (issue 5, item 8)
METRIC_KEYS = (
    "cycles",
    "cycle_period_ms",
    "compute_ms",
    "overruns",
    "faults_injected",
    "stale_stops",
    "max_stop_latency_ms",
    "parse_errors",
    "reconnects",
    "log_records",
    "stop_latency_ms",
    "port_outages_ms",
    "discarded_bytes",
    "out_of_range_frames",
    "safety_hold",
    "safety_holds",
    "acks",
    "driver_restarts",
    "log_lost",
    "camera_reopens",
)
# what `--overwrite` removes from --out: only what this command writes there
_OUTPUTS = ("log", "checkpoints", "fake", "metrics.json", "config.toml", "demo", "stops.json")


@dataclasses.dataclass(frozen=True)
class RobotRunConfig:
    """A robot config file: `[agent]` (seed A's surprise agent, or seed B's curious one with
    its `[learner]`) and `[robot]` (the shell)."""

    agent: Any
    robot: Any
    learner: Any = None  # seed B's LearnerConfig (`agent="rooms"`), None for seed A


def load_config(path: str | pathlib.Path, agent: str = "surprise") -> RobotRunConfig:
    """Read a robot config TOML file: `[agent]` as in `configs/surprise_pen.toml`, `[robot]`;
    for `agent="rooms"`, `[agent]` and `[learner]` as in `configs/robot_rooms.toml`.

    Raises:
      ValueError: naming the file and the key, for an unknown section or key, a value of the
        wrong type or out of its range.
    """
    from curio.config import read_toml

    path = pathlib.Path(path)
    return _parse_tables(read_toml(path), path, agent)


def parse_config(
    text: str, path: str | pathlib.Path = "<config>", agent: str = "surprise"
) -> RobotRunConfig:
    """`load_config` on TOML text, e.g. a log's `meta["config_text"]` (for `curio replay`).

    Args:
      text: the TOML.
      path: what error messages call it.
      agent: "surprise" (seed A's) or "rooms" (seed B's), whose `[agent]` table it is.
    """
    from curio.config import parse_toml

    return _parse_tables(parse_toml(text, path), path, agent)


def _parse_tables(data: dict, path: str | pathlib.Path, agent: str) -> RobotRunConfig:
    """`parse_config` on the file's tables, already read."""
    from curio.agents import surprise
    from curio.config import check_table
    from curio.robot.loop import ROBOT_RANGES, RobotConfig, check_stop_limits

    if agent not in AGENTS:
        raise ValueError(f"agent must be one of {AGENTS}, got {agent!r}")
    if agent == "rooms":
        from curio.agents import rooms

        for name in data:
            if name not in ("agent", "learner", "robot"):
                raise ValueError(
                    f"{path}: unknown section [{name}]; allowed: ['agent', 'learner', 'robot']"
                )
        agent_config, learner = rooms.rooms_config(data, path)
        robot = RobotConfig(
            **check_table(path, "robot", RobotConfig, data.get("robot", {}), ROBOT_RANGES)
        )
        check_stop_limits(robot, path)
        return RobotRunConfig(agent=agent_config, robot=robot, learner=learner)
    sections = {"agent": surprise.AgentConfig, "robot": RobotConfig}
    for name in data:
        if name not in sections:
            raise ValueError(f"{path}: unknown section [{name}]; allowed: {sorted(sections)}")
    # the agent's own ranges, so this file and the surprise experiment's are checked alike
    ranges = {"agent": surprise.RANGES, "robot": ROBOT_RANGES}
    built = {
        name: cls(**check_table(path, name, cls, data.get(name, {}), ranges[name]))
        for name, cls in sections.items()
    }
    check_stop_limits(built["robot"], path)
    return RobotRunConfig(**built)


def _prepare_out(out: pathlib.Path, overwrite: bool) -> None:
    for path in (out, *out.parents):
        if path.exists() and not path.is_dir():
            raise ValueError(f"--out {out}: {path} is a file, not a directory; choose a directory")
    used = [name for name in _OUTPUTS if (out / name).exists()]
    if used and not overwrite:
        raise ValueError(
            f"{out} already holds a run ({', '.join(used)}); choose another --out, or replace "
            "it with --overwrite"
        )
    for name in used:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
    out.mkdir(parents=True, exist_ok=True)


def stop_latencies(events: list[dict], receipts: list[tuple]) -> list[float]:
    """For each stall: ms from its start to the first zero Drive Direct the fake received.

    Args:
      events: the fake's injected faults (`kind`, `t_start`, ...).
      receipts: the fake's (t, right mm/s, left mm/s) of every Drive Direct.

    Returns:
      One latency a stall, in ms; a stall with no zero Drive Direct after it gives inf.

    Note: a zero Drive Direct the agent itself sent (its stop action) also counts, so a
    latency can only be under-, never over-reported by it; seed A's non-reactive behaviour
    does not choose stop.
    """
    out = []
    for event in events:
        if event.get("kind") != "stall":
            continue
        t0 = event["t_start"]
        zero = [t for t, right, left in receipts if t >= t0 and right == 0 and left == 0]
        out.append((min(zero) - t0) * 1e3 if zero else math.inf)
    return out


ROUND_S = 15.0  # a run longer than two rounds gets the faults again every round


def plan_rounds(faults, duration: float, seed: int) -> list:
    """The fake's faults over a run: once over a short run (`fake.plan_faults`); over a run
    longer than 2 · ROUND_S, once every ROUND_S seconds, each round jittered with its own seed
    (a soak meets every fault at many random moments)."""
    from curio.robot import fake

    if duration <= 2 * ROUND_S:
        return fake.plan_faults(faults, duration, seed)
    plan = []
    for r in range(int(duration // ROUND_S)):
        for f in fake.plan_faults(faults, ROUND_S, seed + r):
            plan.append(fake.FaultSpec(f.kind, r * ROUND_S + f.at_s, f.duration_s, **f.params))
    return plan


def cause_latencies(
    events: list[dict],
    receipts: list[tuple],
    *,
    outages: list[tuple[float, float]] = (),
    holds: list[tuple[float, str]] = (),
) -> dict[str, list[float]]:
    """ms from each fault to the first zero Drive Direct the fake received after it, by cause.

    Args:
      events: the faults injected (`kind`, `t_start`), the fake's and the agent's own; each
        kind in STOP_CAUSES is measured from its start (a disconnect is measured by `outages`).
      receipts: the fake's (t, right mm/s, left mm/s) of every Drive Direct.
      outages: (t lost, t back) of the port: `port_outage` is measured from the moment it was
        back (nothing can reach the wheels before).
      holds: the loop's (t, reason) holds: `exception`, `signal` and `overrun` (and `loop`, a
        loop that stopped beating) are measured from the moment the loop or its watchdog saw
        them.

    Returns:
      cause -> latencies in ms (inf for a fault no stop followed).
    """
    import bisect

    zeros = sorted(t for t, right, left in receipts if right == 0 and left == 0)

    def after(t0: float) -> float:
        k = bisect.bisect_left(zeros, t0)
        return (zeros[k] - t0) * 1e3 if k < len(zeros) else math.inf

    out: dict[str, list[float]] = {}
    for event in events:
        cause = STOP_CAUSES.get(event.get("kind"))
        if cause is not None and cause != "port_outage":
            out.setdefault(cause, []).append(after(event["t_start"]))
    for _, back in outages:
        out.setdefault("port_outage", []).append(after(back))
    for t, reason in holds:
        if reason in ("exception", "signal", "overrun", "loop"):
            out.setdefault(reason, []).append(after(t))
    return out


def _summary(values: list[float]) -> dict:
    finite = [v for v in values if math.isfinite(v)]
    return {
        "count": len(values),
        "never_stopped": len(values) - len(finite),
        "p50": sorted(finite)[len(finite) // 2] if finite else None,
        "max": max(finite) if finite else None,
    }


def run(
    *,
    port: str,
    model: str = "create2",
    camera: str | None = None,
    config_path: str | pathlib.Path | None = None,
    duration: float | None = None,
    faults: list[str] | str = (),
    out: str | pathlib.Path = "runs/robot",
    overwrite: bool = False,
    view: bool = True,
    teleop: bool = False,
    agent: str = "surprise",
    run_dir: str | pathlib.Path | None = None,
    keys=None,
    err=None,
) -> int:
    """Run the agent on a robot (or the fake) and write the logs, checkpoints and metrics.

    With `teleop`, the keyboard drives instead of the agent (`curio.robot.teleop`): the same
    loop, watchdog and log, and every decision's frame, speeds and action recorded in
    `out/demo` for seed B's imitation (`[demo] files` in a rooms config). `keys`, an iterable
    of key characters, stands in for the terminal (for tests and scripts).

    `agent="rooms"` runs seed B's curious agent (`curio.agents.rooms`): it acts in the cycle,
    and its networks learn on a thread beside the loop (`curio.robot.trainer`); `run_dir`, a
    `curio rooms` run, gives the pre-trained networks (else fresh ones). On the fake Create
    the body then drives in the rooms world, and `metrics.json` counts the rooms it entered.
    Its decisions are recorded in `out/demo` as tele-operation's are.

    Returns:
      The exit code: 0 for a run that ended by its duration or a signal, 1 when the loop
      stopped on an exception (the wheels stopped, the log and a checkpoint written).

    Raises:
      ValueError: a bad argument, a used --out without overwrite, or a bad config.
    """
    err = err if err is not None else sys.stderr
    out = pathlib.Path(out)
    fake_port = port == "fake"
    if camera is None:
        camera = "fake" if fake_port else "0"
    if faults and not fake_port:
        raise ValueError("--faults needs --port fake: only the fake Create injects faults")
    if camera == "fake" and not fake_port:
        raise ValueError("--camera fake needs --port fake: the fake camera renders the fake's pen")
    if model not in ("create1", "create2"):
        raise ValueError(f"--model must be create1 or create2, got {model!r}")
    if agent not in AGENTS:
        raise ValueError(f"--agent must be one of {', '.join(AGENTS)}, got {agent!r}")
    if teleop and agent != "surprise":
        raise ValueError(
            f"--teleop drives from the keyboard instead of an agent: give --teleop or --agent "
            f"{agent}, not both"
        )
    if run_dir is not None and agent != "rooms":
        raise ValueError(
            "--run gives seed B's pre-trained networks: it needs --agent rooms (seed A's "
            "surprise agent has none)"
        )
    if teleop and keys is None and not sys.stdin.isatty():
        raise ValueError("--teleop reads keys from a terminal, and stdin is not one")
    from curio.config import find_config, read_text

    # a path, a shipped config's name, or configs/NAME.toml from any directory (the default)
    config_path = find_config(config_path if config_path is not None else DEFAULT_CONFIGS[agent])
    # read once: the run records (config.toml, the log's meta) the very text it parsed
    config_text = read_text(config_path)
    config = parse_config(config_text, config_path, agent)
    pretrained = fake_fov = None
    if run_dir is not None:
        from curio.agents import rooms

        pretrained = rooms.load_pretrained(run_dir)
        # the fake's rooms camera sees as the run's networks learned to (else the world's 60°)
        fake_fov = pretrained.fov
    _prepare_out(out, overwrite)
    try:
        # SIGINT and SIGTERM while it starts (the fake, the driver, the agent's compile: seconds)
        # end it with one line and nothing left, until the loop handles them itself
        with Interrupts() as start_signals:
            return _run_prepared(
                start_signals=start_signals,
                port=port,
                model=model,
                camera=camera,
                duration=duration,
                faults=faults,
                out=out,
                view=view,
                teleop=teleop,
                keys=keys,
                err=err,
                config=config,
                config_text=config_text,
                fake_port=fake_port,
                agent_name=agent,
                run_dir=run_dir,
                pretrained=pretrained,
                fake_fov=fake_fov,
            )
    except BaseException:
        if not (out / "metrics.json").exists():
            # a failed start (or one interrupted before its first cycle) leaves nothing that
            # would block a retry: what it wrote goes (a run that had cycles keeps its log)
            _clean_failed(out)
        raise


def _clean_failed(out: pathlib.Path) -> None:
    log_dir = out / "log"
    has_records = log_dir.is_dir() and any(log_dir.glob("chunk_*.bin"))
    if has_records:
        return
    for name in _OUTPUTS:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        elif path.exists():
            path.unlink()


def _run_prepared(
    *,
    port,
    model,
    camera,
    duration,
    faults,
    out,
    view,
    teleop,
    keys,
    err,
    config,
    config_text,
    fake_port,
    agent_name="surprise",
    run_dir=None,
    pretrained=None,
    fake_fov=None,
    start_signals: Interrupts,
) -> int:
    import json
    import time

    (out / "config.toml").write_text(config_text)

    from curio.robot import oi

    rooms = agent_name == "rooms"
    rc = config.robot
    the_model = oi.MODELS[model]
    stream_ids = tuple(the_model.stream_ids)
    oi.check_stream_budget(stream_ids, the_model.baud)
    starting = handle = cam = link = learning = None
    loop = None
    plan = []
    code = 0
    try:
        if fake_port:
            from curio.robot import fake

            # planned over the loop's run, and injected from here once the loop has started
            # (the fake's own schedule would count from its start, before the agent compiles)
            if faults:
                plan = plan_rounds(faults, duration or 60.0, rc.seed)
            # its child starts (imports JAX, builds its world: seconds) while this process
            # imports what it runs; waited for below
            starting = fake.start(
                model,
                faults=(),
                seed=rc.seed,
                camera=camera == "fake",
                record_dir=out / "fake",
                # just below the driver: it stands in for the Create's own processor
                priority=(max(rc.driver_rt_priority - 1, 0), rc.driver_nice),
                # seed B's agent drives in seed B's world, seen as its networks learned it
                world="rooms" if rooms else "pen",
                fov=fake_fov,
            )

        import jax
        import numpy as np

        from curio import log, programs
        from curio.agents.checkpoint import Checkpointer
        from curio.agents.surprise import SIGNALS, SurpriseAgent
        from curio.robot.camera import Camera
        from curio.robot.driver import DriverLink
        from curio.robot.loop import SAFETY_HOLDS, Loop, make_step
        from curio.robot.view import View

        if teleop or rooms:
            from curio.agents import keyboard
        if teleop:
            from curio.robot import teleop as teleop_shell

        if starting is not None:
            handle = starting.wait()
            port = handle.port
        start_signals.check()
        size = (rc.image_height, rc.image_width)
        if camera == "fake":
            cam = handle.camera()
        elif teleop or rooms:  # seed B's input straight from the grabber
            cam = Camera(camera, size=keyboard.IMAGE_SHAPE[:2], channels=1)
        else:
            cam = Camera(camera, size=size)
        cam.start()
        # the driver process owns the port and stops the wheels when commands stop coming
        link = DriverLink(
            port,
            the_model,
            stream_ids,
            latch_s=rc.latch_s,
            stale_s=rc.watchdog_cycles * rc.period,
            poll_s=rc.watchdog_poll,
            restop_s=rc.restop_interval,
            camera_stale_s=rc.camera_stale_s,
            rt_priority=rc.driver_rt_priority,
            nice=rc.driver_nice,
        )
        link.open()

        key = jax.random.key(rc.seed)
        meta = {
            "model": model,
            "dt": rc.period,
            "stream_ids": list(stream_ids),
            "packet_names": {str(i): oi.packet(i, the_model).name for i in stream_ids},
            "config_text": config_text,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "port": str(port) if not fake_port else "fake",
            "camera": str(camera),
            "camera_size_read_back": list(cam.size) if cam.size else None,
            "safety_hold_codes": ["none", *SAFETY_HOLDS],  # the log's `safety_hold` field
            "jax": jax.__version__,
        }
        if teleop:
            drive = keyboard.TeleopConfig()
            meta.update(mode="teleop", **dataclasses.asdict(drive))
            agent = keyboard.Keyboard(drive)
            step = make_step(agent.act, key)
            init = jax.jit(agent.init)
            demo = log.Writer(out / "demo", meta, chunk_records=8)  # about 1 s of decisions
            extra = dict(
                checkpointer=None, not_taken=agent.not_taken, trainer=teleop_shell.recorder(demo)
            )
        elif rooms:
            from curio.agents.rooms import ACTION_NAMES, IMAGE_SHAPE, RoomsAgent
            from curio.robot.trainer import Learning, decision_recorder

            learner_config, nets = (
                (pretrained.learner, pretrained.nets)
                if pretrained is not None
                else (config.learner, None)
            )
            agent = RoomsAgent(config.agent, learner_config, pretrained=nets)
            # the step and its hold come whole from `curio.programs`, as seed A's do below (the
            # networks are the state's, an input); the initialisation closes over the
            # pre-trained networks, so it is jitted as it is
            kept = repr(
                (model, config.agent, learner_config, rc.seed, tuple(cam.size or IMAGE_SHAPE))
            )
            kept_jit = functools.partial(programs.Kept, key=kept, background=False)
            # a cycle returns only what it changed: the networks are not copied every 30 ms
            step = make_step(
                agent.cycle,
                jax.random.fold_in(key, 1),
                advance=agent.advance,
                view=agent.acting,
                jit=functools.partial(kept_jit, name="robot-rooms-step"),
            )
            init = jax.jit(agent.init)
            meta.update(
                mode="rooms",
                agent="rooms",
                run=None if run_dir is None else str(run_dir),
                action_names=list(ACTION_NAMES),
                image_shape=list(IMAGE_SHAPE),
                decision_cycles=config.agent.decision_cycles,
                speed_step=agent.learner_config.speed_step,
                max_speed=agent.learner_config.max_speed,
                learner=dataclasses.asdict(agent.learner_config),
            )
            ckpt = Checkpointer(out / "checkpoints", max_to_keep=rc.checkpoint_keep)
            # every decision's frame, speeds and executed action, as tele-operation records them
            demo = log.Writer(out / "demo", meta, chunk_records=8)
            beside = None
            if rc.learner_process:
                from curio.robot.learner import LearnerProcess

                # the child builds the same agent; the pre-trained networks come with the state
                beside = LearnerProcess(
                    functools.partial(RoomsAgent, config.agent, learner_config),
                    nice=rc.learner_nice,
                )
            learning = Learning(
                agent,
                lambda: loop.state,
                lambda update: loop.post(update),
                jax.random.fold_in(key, 2),
                record=decision_recorder(demo),
                err=err,
                beside=beside,
            )
            extra = dict(
                checkpointer=ckpt,
                not_taken=kept_jit(agent.not_taken, name="robot-rooms-hold"),
                trainer=learning.run,
                # the thread records decisions between updates: 30 s of cycles wait for it
                trainer_queue=1024,
            )
        else:
            agent = SurpriseAgent(config.agent)
            curious_start = round(rc.curious_after_s / rc.period)

            def prepare(state, cycle):
                return state._replace(curious_mode=cycle >= curious_start)

            # the step, its hold and the initialisation come whole from `curio.programs` where
            # the command keeps them (loaded on threads from here, while the log and the loop
            # are built and the first frames awaited): a second start neither traces nor lowers
            # them. Their key: all they close over besides curio's code (the config, the seed's
            # key, the cycle the curiosity starts) and the observation's shapes (the model's
            # sensors, the camera's size)
            kept = repr((model, config.agent, rc.seed, curious_start, tuple(cam.size or size)))
            kept_jit = functools.partial(programs.Kept, key=kept, background=False)
            step = make_step(
                agent.act,
                jax.random.fold_in(key, 1),
                prepare=prepare,
                jit=functools.partial(kept_jit, name="robot-step"),
            )
            init = kept_jit(agent.init, name="robot-init")
            meta.update(
                gvf_names=list(agent.horde.names),
                delta_sign=np.asarray(agent.sign).tolist(),  # the logged δ's sign per GVF
                signal_names=list(SIGNALS),
                policy_names=["rotate", "forward"],
                feature_groups={k: list(v) for k, v in agent.horde.spec.features.items()},
                curious_start_cycle=curious_start,
            )
            ckpt = Checkpointer(out / "checkpoints", max_to_keep=rc.checkpoint_keep)
            # a held cycle is learned as the stop the wheels did (the loop's warm-up compiles it)
            extra = dict(checkpointer=ckpt, not_taken=kept_jit(agent.not_taken, name="robot-hold"))
        writer = log.Writer(out / "log", meta, chunk_records=rc.log_chunk_records)
        loop = Loop(
            step=step,
            state=None,
            link=link,
            camera=cam,
            writer=writer,
            config=rc,
            model=the_model,
            stream_ids=stream_ids,
            **extra,
        )
        loop.wait_ready(rc.startup_timeout_s)
        obs, _, _ = loop.observation()
        # jitted: one program, loaded from the compilation cache on a second start, where
        # its operations one by one took 0.64 s warm and 2.5 s cold (seed A's; 0.15 s and
        # 0.9 s jitted). The values agree to rounding; `curio replay` reads the logged ones
        loop.state = init(jax.random.fold_in(key, 0), obs)
        if rooms:
            print(
                "curio robot: seed B's agent with "
                + (f"the networks pre-trained in {run_dir}" if run_dir else "fresh networks")
                + (
                    "; its learner process compiles beside the start"
                    if rc.learner_process
                    else "; compiling its update ..."
                ),
                file=err,
            )
            learning.warm(loop.state)
        elif not teleop:
            # the first cycle learns from the transition out of these features: `curio replay`
            # reads them to rerun the log exactly
            s0 = loop.state
            log.write_json(
                out / "log",
                "initial.json",
                {
                    "x": {k: np.asarray(v).tolist() for k, v in s0.x.items()},
                    "signals": np.asarray(s0.signals).tolist(),
                    "action": int(s0.action),
                    "mu": float(s0.mu),
                },
            )
        print(
            f"curio robot: {model} on {'the fake Create' if fake_port else port}, camera "
            f"{camera} ({cam.size[1]}×{cam.size[0]} read back), the driver at "
            f"{link.priority} priority, compiling the "
            f"{'keyboard' if teleop else 'agent'} step ...",
            file=err,
        )
        compile_t0 = time.perf_counter()
        loop.warm()
        # seed B's step is a function around its Kept program (make_step's advance)
        steps = (init, step, getattr(step, "jitted", None), extra["not_taken"])
        kept_programs = [f for f in steps if isinstance(f, programs.Kept)]
        if kept_programs and all(f.whole for f in kept_programs):
            how = "loaded whole from the store of programs"
        else:
            how = "from the compilation cache where it held them"
        print(
            f"curio robot: compiled in {time.perf_counter() - compile_t0:.1f} s "
            f"(the step and its hold; {how})",
            file=err,
        )
        start_signals.check()  # a Ctrl-C during the compile, if something caught its raise
        view = view and not teleop  # the live view shows the agent's predictions
        if view:
            live = View(
                loop.snapshot, meta.get("gvf_names", []), meta.get("policy_names", []), stream=err
            )
            live.start()
        print(
            f"curio robot: running{f' for {duration} s' if duration else ' until Ctrl-C'}; "
            f"logging to {out / 'log'}",
            file=err,
        )
        if teleop:
            print(
                "curio robot: drive with q/a (left wheel up/down) and e/d (right wheel), space "
                f"stops, x ends; recording decisions in {out / 'demo'}",
                file=err,
            )
            teleop_shell.start_keys(loop, keys)
        injector = _Injector(handle, plan)
        acker = _Acker(link, err, keys_from_terminal=view and sys.stdin.isatty())
        try:
            start_signals.release()  # the loop handles SIGINT and SIGTERM from here
            injector.start()
            acker.start()
            loop.run(duration)
        except Exception as exc:  # the loop has stopped the wheels, logged and checkpointed
            print(f"\ncurio robot: stopped on an error: {type(exc).__name__}: {exc}", file=err)
            code = 1
        finally:
            injector.close()
            acker.close()
            if view:
                live.close()
            if teleop or rooms:
                demo.close()  # after the loop ended its recorder
            if not teleop:
                ckpt.close()
    finally:
        if learning is not None:
            learning.close()  # the learner process, after the loop has ended its thread
        if link is not None:
            link.close()  # idempotent: the loop has closed it already
        if cam is not None:
            cam.close()
        events, receipts = [], []
        if handle is not None:
            try:
                events, receipts = handle.events(), handle.drive_receipts()
            finally:
                handle.close()
        elif starting is not None:  # failed or interrupted before the fake streamed
            starting.cancel()
        if plan:
            events = sorted(events + injector.events, key=lambda e: e["t_start"])

    stats = link.stats()
    logged = log.read(out / "log")
    latencies = stop_latencies(events, receipts)
    holds = list(loop.watchdog.stops)
    if loop.watchdog.signal_t is not None:
        holds = [(t, r) for t, r in holds if r != "signal"] + [(loop.watchdog.signal_t, "signal")]
    by_cause = cause_latencies(events, receipts, outages=link.outages, holds=holds)
    kinds: dict[str, int] = {}
    for event in events:
        kinds[event["kind"]] = kinds.get(event["kind"], 0) + 1
    metrics = {
        **loop.metrics(),
        "faults_injected": kinds,
        "max_stop_latency_ms": (max(latencies) if latencies else None),
        "parse_errors": stats.parse_errors,
        "reconnects": stats.reconnects,
        "log_records": len(logged),
        "stop_latency_ms": (
            {cause: _summary(v) for cause, v in sorted(by_cause.items())} if handle else None
        ),
        "port_outages_ms": [round((b - a) * 1e3, 1) for a, b in link.outages],
        "discarded_bytes": stats.discarded_bytes,
        "out_of_range_frames": stats.out_of_range,
        "safety_hold": link.safety_hold,
        "safety_holds": loop.safety_holds,
        "acks": acker.acks,
        "driver_restarts": link.restarts,
        "log_lost": _log_lost(logged, loop.writer),
        "camera_reopens": getattr(cam, "reopens", 0),
    }
    if metrics["max_stop_latency_ms"] == math.inf:
        metrics["max_stop_latency_ms"] = None  # a stall that no stop followed: see the log
        print("curio robot: a stall was never followed by a zero Drive Direct", file=err)
    metrics = {k: metrics[k] for k in METRIC_KEYS}
    if teleop:
        try:
            recorded = log.read(out / "demo").records
        except ValueError:  # nothing was recorded: the run ended before its first decision
            recorded = {}
        metrics["demo_decisions"] = len(recorded.get("action", ()))
        metrics["demo_key_decisions"] = int(np.sum(recorded.get("action", np.zeros(0)) >= 0))
    if rooms:
        entered = handle.rooms_entered() if handle is not None else None
        metrics["rooms_entered"] = None if entered is None else len({r for _, r in entered})
        metrics["rooms"] = None if entered is None else [r for _, r in entered]
        metrics["learner"] = {**learning.summary(), "dropped": loop.summary.trainer_dropped}
        decision = logged.records.get("decision", np.zeros(0)).astype(bool)
        metrics["decisions"] = int(np.sum(decision))
        # the agent's step each cycle, as `compute_ms`, split: the networks run at decisions
        compute = logged.records.get("compute_ms", np.zeros(0))
        metrics["act_ms"] = {
            "decisions": _percentiles(compute[decision]),
            "others": _percentiles(compute[~decision]),
        }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    # every stop's trail, for finding where a long one spent its time: the faults (the fake's
    # and the agent's own), the agent's watchdog holds, the driver's stops, the port's outages
    # (all time.monotonic(); the fake's receipts are in fake/drive_receipts.jsonl)
    trail = {
        "faults": events,
        "watchdog": [list(h) for h in holds],
        "driver": [list(h) for h in link.stops],
        "outages": [list(o) for o in link.outages],
        "priority": {"driver": link.priority, "fake": getattr(handle, "priority", None)},
        "driver_max_gap_ms": link.max_gap_ms,
        # [t, ms the driver's select overslept its poll, ms of the turn before it]
        "driver_slow_turns": link.slow,
    }
    (out / "stops.json").write_text(json.dumps(trail))
    s = loop.summary
    print(
        f"curio robot: {s.cycles} cycles ({s.reason}), period p99 "
        f"{_fmt(metrics['cycle_period_ms']['p99'])} ms, step p99 "
        f"{_fmt(metrics['compute_ms']['p99'])} ms, {s.overruns} overruns, "
        f"{metrics['stale_stops']} stale stops, max stop latency "
        f"{_fmt(metrics['max_stop_latency_ms'])} ms, {metrics['parse_errors']} parse errors, "
        f"{metrics['reconnects']} reconnects, {metrics['log_records']} records logged"
        + (f", {s.passive_drops} drops to Passive" if s.passive_drops else ""),
        file=err,
    )
    print(f"curio robot: metrics in {out / 'metrics.json'}", file=err)
    if rooms:
        lm = metrics["learner"]
        print(
            f"curio robot: seed B's agent made {metrics['decisions']} decisions (step p99 "
            f"{_fmt(metrics['act_ms']['decisions']['p99'])} ms at decisions, "
            f"{_fmt(metrics['act_ms']['others']['p99'])} ms between) and "
            f"{lm['updates']} updates (update p50 {_fmt(lm['update_ms']['p50'])} ms, max "
            f"{_fmt(lm['update_ms']['max'])} ms)"
            + (f"; the learner stopped: {lm['error']}" if lm["error"] else "")
            + (
                f"; rooms entered: {metrics['rooms_entered']} of 6 {metrics['rooms']}"
                if metrics["rooms_entered"] is not None
                else "; rooms entered: not known off the fake Create"
            ),
            file=err,
        )
    if teleop:
        print(
            f"curio robot: recorded {metrics['demo_decisions']} decisions, "
            f"{metrics['demo_key_decisions']} with a key, in {out / 'demo'}; add it to a rooms "
            f'config as [demo] files = ["{out / "demo"}"]',
            file=err,
        )
    return code


class _Injector:
    """Injects planned faults into the fake at their times after `start()`, from a thread."""

    def __init__(self, handle, plan):
        import threading

        self.handle, self.plan = handle, sorted(plan, key=lambda f: f.at_s)
        self.events: list[dict] = []  # the agent faults this process did to itself
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="curio-faults", daemon=True)

    def start(self) -> None:
        import time

        self.t0 = time.monotonic()
        if self.plan:
            self._thread.start()

    def _run(self) -> None:
        import time

        for spec in self.plan:
            if self._stop.wait(max(0.0, self.t0 + spec.at_s - time.monotonic())):
                return
            try:
                if spec.kind in ("agent_hang", "agent_kill"):
                    self._agent_fault(spec)
                else:
                    self.handle.inject(spec.kind, duration_s=spec.duration_s, **spec.params)
            except Exception as exc:  # a fault that cannot be injected must not stop the run
                print(f"curio robot: could not inject {spec.kind}: {exc!r}", file=sys.stderr)

    def _agent_fault(self, spec) -> None:
        """What the fake cannot do: hang this process with the GIL held, or kill it."""
        import ctypes
        import os
        import signal
        import time

        t = time.monotonic()
        self.events.append({"kind": spec.kind, "t_start": t, "t_end": t + spec.duration_s})
        if spec.kind == "agent_kill":
            os.kill(os.getpid(), signal.SIGKILL)
        # libc's usleep through ctypes.PyDLL, which keeps the GIL for the whole call (CDLL
        # would release it): no thread of this process runs, the watchdog's included
        usleep = ctypes.PyDLL(None).usleep
        usleep.argtypes = [ctypes.c_uint]
        usleep(int(spec.duration_s * 1e6))

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


class _Acker:
    """The operator's acknowledgement of a safety hold: the key `r` on the terminal (when the
    live view is on one), or SIGUSR1 (`kill -USR1 PID`, `systemctl kill -s USR1 curio-robot`).
    Each ends the driver's hold after a cliff, a wheel drop or a drop to Passive."""

    def __init__(self, link, err, *, keys_from_terminal: bool):
        self.link, self.err = link, err
        self.keys_from_terminal = keys_from_terminal
        self.acks = 0
        self._previous = None

    def ack(self) -> None:
        cause = self.link.safety_hold
        if cause is None:
            return
        self.link.ack()
        self.acks += 1
        print(
            f"\ncurio robot: the operator acknowledged the {cause} hold; re-arming", file=self.err
        )

    def start(self) -> None:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGUSR1, lambda signum, frame: self._later())
        if self.keys_from_terminal:
            threading.Thread(target=self._keys, name="curio-ack-keys", daemon=True).start()

    def _later(self) -> None:
        import threading

        # not in the handler itself: it may interrupt code that holds a lock ack needs
        threading.Thread(target=self.ack, name="curio-ack", daemon=True).start()

    def _keys(self) -> None:
        from curio.agents import keyboard

        for ch in keyboard.terminal_keys():
            if ch == "r":
                self.ack()

    def close(self) -> None:
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGUSR1, self._previous)
            self._previous = None


def _log_lost(logged, writer) -> dict:
    """What the log lost: records appended but not read back, chunks the disk refused, gaps."""
    report = getattr(logged, "report", None)
    return {
        "appended": int(getattr(writer, "appended", 0)),
        "read_back": len(logged),
        "failed_chunks": int(getattr(writer, "failed_chunks", 0)),
        "skipped_chunks": len(logged.skipped_chunks),
        "gaps": [] if report is None else [list(g) for g in report.gaps],
    }


def _percentiles(values) -> dict:
    import numpy as np

    if not len(values):
        return {"p50": None, "p99": None, "max": None}
    v = np.asarray(values, np.float64)
    p50, p99 = (float(x) for x in np.percentile(v, [50, 99]))
    return {"p50": p50, "p99": p99, "max": float(v.max())}


def _fmt(value) -> str:
    return "-" if value is None else f"{value:.1f}"
