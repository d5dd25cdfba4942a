"""``grasp-station pick --hardware SCENARIO.yaml [--dry-run] [--camera lcm|realsense]``: one pick
on a real cell.

The control side only (station/loop/hardware.py) on the scenario's LCM bus: Drake's
``drake-iiwa-driver`` and ``drake-schunk-driver`` answer there, and the camera's images come as
``DRAKE_RGBD_CAMERA_IMAGES_<name>`` (``lcmt_image_array``), or with ``--camera realsense`` from a
RealSense on USB read in this process (station/sim/realsense.py: intrinsics that differ from the
scenario camera's exit 2, no frames within 5 s exits 1, both before anything is sent). It runs in
real time: wait for robot status (none in ``hardware.first_status_timeout_s``: exit 1, nothing
sent), bring the arm home at the supervisor's speed limit, detect, plan, pick. A fault (status
lost, a command outside the workspace box) holds and exits 1 with one line; RealSense frames that
stop coming mid-run end the run there (no further command is sent), one line, exit 1.
``--dry-run`` plans the pick, prints it and sends nothing.
"""

from __future__ import annotations

import sys

import numpy as np

from station.commands import common

NO_BUS = "memq://null"


def _bus_url(config) -> str:
    from pydrake.manipulation import IiwaDriver

    bus = config.model_drivers[config.driven(IiwaDriver)].lcm_bus
    url = config.lcm_buses[bus].lcm_url
    if not url or url == NO_BUS:
        raise common.UsageError(f"lcm_buses.{bus}.lcm_url: {url or 'empty'} reaches no robot; hardware "
                                "mode needs the robot's bus (e.g. udpm://239.255.76.67:7667?ttl=0)")
    return url


def print_plan(plan) -> None:
    """The planned motion: grasp pose, opening, keyframe times and the joint positions there."""
    p = np.asarray(plan.X_WG_grasp)[:3, 3]
    print(f"grasp frame at ({', '.join(f'{v:.3f}' for v in p)}) m, opening {plan.opening_m * 1000:.1f} mm, "
          f"{len(plan.times)} joint knots over {plan.times[-1]:.2f} s")
    for name, t in plan.keyframe_times.items():
        q = plan.q[min(int(np.searchsorted(plan.times, t)), len(plan.times) - 1)]
        print(f"  {name:>9}  t = {t:5.2f} s  q = [{', '.join(f'{v:+.3f}' for v in q)}] rad")


def run(args, prog: str) -> int:
    from pydrake.lcm import DrakeLcm
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.lcm import LcmInterfaceSystem

    from station.loop.hardware import HardwarePickLoop, Outcome
    from station.loop.sources import make_source
    from station.sim.realsense import RealSenseCamera, RealSenseNoFrames

    if args.source == "oracle" or args.sources:
        raise common.UsageError("--hardware: one --source that looks at images (the oracle needs "
                                "the simulator's ground truth)")
    if args.policy == "both":
        raise common.UsageError("--hardware: one --policy (top1 or center)")
    config = common.load_station_config(args.hardware, args.package_path)
    options = common.sources_weights([args.source], args.weights, config.detector_weights).get(args.source, {})
    url = _bus_url(config)
    camera = None
    try:
        if args.camera == "realsense":   # opened first: a camera that does not fit stops us early
            camera = RealSenseCamera(config)
        builder = DiagramBuilder()
        lcm = DrakeLcm(url)
        builder.AddSystem(LcmInterfaceSystem(lcm))
        source = make_source(args.source, **options)
        loop = HardwarePickLoop(config, source, lcm, policy=args.policy, dry_run=args.dry_run,
                                builder=builder, images=camera)
        simulator = Simulator(builder.Build())
        simulator.set_target_realtime_rate(1.0)
        simulator.Initialize()
        print(f"hardware mode on {url}, images from {args.camera}"
              f"{' (dry run: nothing is sent)' if args.dry_run else ''}", flush=True)
        result = loop.run(simulator, max_s=args.wall_limit)
    except RealSenseNoFrames as e:       # the camera stopped: the simulator (and every command) with it
        print(f"{prog}: {e}", file=sys.stderr)
        return 1
    finally:
        if camera is not None:
            camera.close()
    if result.plan is not None:
        print_plan(result.plan)
    if result.outcome in (Outcome.FAULT, Outcome.TIMEOUT):
        print(f"{prog}: {result.message} ({result.commands_sent} commands sent)", file=sys.stderr)
        return 1
    print(f"{result.outcome.value}: {result.message} ({result.commands_sent} commands sent)")
    return 0
