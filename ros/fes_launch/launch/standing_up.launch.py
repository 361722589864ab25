"""``ros2 launch fes_launch standing_up.launch.py [strategy:=pdmr] [mode:=lockstep] ...``: the graph.

The same nodes with the same parameters as ``fes-launch`` with the same options: the node table is
``fes_launch.launch.Launch.commands()`` itself (package, executable, every ``--ros-args`` entry),
so the two cannot drift.  Like fes-launch, each launch makes a run directory (the printed
``logs in``: ``auth.key``, ``patient.json``, the e-stop latch, the plant's tick log) that the
nodes are pointed at.  What fes-launch does beyond starting the nodes is not done here: no
supervision (a dead or hung node is not named, the graph is not stopped), no summary, no
``--record`` (run ``ros2 run bags fes-record`` beside it); the domain and discovery are the
shell's (``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE``).  Needs ``launch`` and
``launch_ros`` (a ROS 2 install: not in the pip wheels; ``docs/WORKSPACE.md``).
"""
from __future__ import annotations

#: launch argument -> (fes-launch option, description); every default is empty: the option is
#: then left out and fes-launch's own default applies (``fes-launch --help``).
ARGUMENTS = {
    "strategy": ("--strategy", "stimulation strategy (none, open_loop, chrelms, pdmr, ...)"),
    "patient": ("--patient", "named patient or patient file (.toml / .json)"),
    "mode": ("--mode", "lockstep (the plant is the clock) or realtime"),
    "rate_hz": ("--rate-hz", "control tick rate [Hz]"),
    "duration": ("--duration", "simulated seconds"),
    "sensors": ("--sensors", "ideal or imu (adds the IMU estimator)"),
    "params_file": ("--params-file", "ROS 2 parameter YAML for every node"),
    "log_dir": ("--log-dir", "the run directory (default: a new temporary one)"),
    "executor": ("--executor", "every node's rclpy executor (events or single_threaded)"),
}


def fes_launch_argv(values: dict[str, str]) -> list[str]:
    """The fes-launch command line of these launch argument values (an empty value: left out)."""
    argv: list[str] = []
    for name, (option, _) in ARGUMENTS.items():
        if values.get(name, ""):
            argv += [option, values[name]]
    return argv


def graph_actions(values: dict[str, str]) -> list:
    """One ``launch_ros.actions.Node`` per node fes-launch would start with these options."""
    from launch_ros.actions import Node

    from fes_launch.launch import Launch, build_parser

    launch = Launch(build_parser().parse_args(fes_launch_argv(values)))
    print(f"standing_up.launch.py: logs in {launch.run_dir}", flush=True)
    env = launch.child_env()
    return [Node(package=c.package, executable=c.executable, ros_arguments=list(c.ros_args),
                 additional_env=env, output="screen") for c in launch.commands()]


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    def nodes(context, *_args, **_kwargs):
        return graph_actions({name: context.launch_configurations.get(name, "") for name in ARGUMENTS})

    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value="", description=f"{text} (fes-launch {option})")
          for name, (option, text) in ARGUMENTS.items()),
        OpaqueFunction(function=nodes),
    ])
