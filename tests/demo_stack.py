"""The demo stack: a stack table of test fixtures (`demo_procs`, `fixture_procs`) that exercises
the runtime without the vehicle processes. A test config selects it with
`stack = "demo_stack:DEMO"` and enables the extra processes it needs (`[process.staller]`)."""

from vilrt.config import ProcessConfig
from vilrt.core.stack import BENCH, Stack
from vilrt.msgs.topics import ESTOP, SIM_SERVER, SURROUNDINGS, cycle_topic
from vilrt.shm.namespace import record_dtype

DEMO_SIGNAL = cycle_topic("demo.signal", record_dtype(("value", "<f8"), ("rate", "<f8"), ("index", "<u8")),
                          "a deterministic chirp, the input of the demo tracker")
DEMO_TRACKED = cycle_topic("demo.tracked", record_dtype(("value", "<f8"), ("error", "<f8"), ("input_age_s", "<f8"),
                                                        ("stale", "u1")), "first-order tracking of demo.signal")
DEMO_STATS = cycle_topic("demo.stats", record_dtype(("received", "<u8"), ("lost", "<u8"), ("mean_error", "<f8")),
                         "every demo.tracked record counted in order")
DEMO_TOPICS = ("demo.signal", "demo.tracked", "demo.stats")

DEMO = Stack(processes=(
    ProcessConfig(name="demo_signal", entry="demo_procs:demo_signal", rate_hz=10.0, writes=("demo.signal",)),
    ProcessConfig(name="demo_tracker", entry="demo_procs:demo_tracker", rate_hz=100.0, critical=True,
                  heartbeat_timeout_s=1.0, writes=("demo.tracked",), reads=("demo.signal",)),
    ProcessConfig(name="demo_monitor", entry="demo_procs:demo_monitor", rate_hz=5.0, writes=("demo.stats",),
                  reads=("demo.tracked",)),
    # off unless a test enables them
    ProcessConfig(name="staller", entry="fixture_procs:staller", rate_hz=50.0, critical=True, heartbeat_timeout_s=0.5,
                  enabled=False),
    ProcessConfig(name="broken", entry="fixture_procs:broken_setup", rate_hz=10.0, enabled=False),
    ProcessConfig(name="raiser", entry="fixture_procs:raiser", rate_hz=10.0, enabled=False),
    ProcessConfig(name="gil_holder", entry="fixture_procs:gil_holder", rate_hz=10.0, enabled=False),
    ProcessConfig(name="dump", entry="fixture_procs:TopicDump", rate_hz=20.0, enabled=False, reads=DEMO_TOPICS,
                  reads_in_order=True),
    ProcessConfig(name="recorder", entry="vilrt.processes.recorder:recorder", rate_hz=10.0, enabled=False, reads=("*",),
                  reads_in_order=True),
    ProcessConfig(name="affinity_probe", entry="fixture_procs:affinity_probe", rate_hz=10.0, enabled=False),
    ProcessConfig(name="simserver", entry="fixture_procs:FinishingSimServer", rate_hz=10.0, enabled=False,
                  writes=("sim.server",)),  # reports its scenario finished (VILRT_TEST_FINISH_S)
    # a stand-in for the car (bench only, as the plant) and a vehicle-computer process, stamping their exits
    ProcessConfig(name="car_stand_in", entry="fixture_procs:ExitStamp", rate_hz=10.0, enabled=False, profiles=BENCH),
    ProcessConfig(name="driver", entry="fixture_procs:ExitStamp", rate_hz=10.0, enabled=False),
    ProcessConfig(name="surroundings", entry="fixture_procs:colliding_surroundings", rate_hz=10.0, enabled=False,
                  writes=("sim.surroundings",)),
    # a process whose restart starts its state over (as the simulation server's world)
    ProcessConfig(name="world", entry="fixture_procs:idle", rate_hz=10.0, enabled=False, resumes=False),
), topics=(ESTOP, DEMO_SIGNAL, DEMO_TRACKED, DEMO_STATS, SIM_SERVER, SURROUNDINGS))


def enable(*names: str) -> str:
    """Config text that enables the demo stack's optional processes `names`."""
    return "".join(f"\n[process.{name}]\nenabled = true\n" for name in names)
