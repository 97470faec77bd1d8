"""The dual-arm study graph: simulator, controller, scenario and (optionally) the recorder.

    ros2 launch dualarm_sim study.launch.py law:=ssmc mode:=lockstep record:=true \
        bag:=runs/ssmc_bag scenario_file:=config/study_cumulative.yaml

The four files are parameter files that ROS loads into the nodes, the way
ros2_control_demos hand their controllers' configuration over; no node opens a file.
The description (`description.*` under `/**`) goes to every node, the scenario
(`scenario.*` under `/**`) to the scenario node, the controller (its reference) and the
simulator (its start pose), the controller file to the controller (its `controller:`
gains) and the simulator: the control rate is named once, as `rate_hz` under `/**`
of the controller file, so the two cannot disagree. The simulator file gives the
simulator the settings it changes (sub-step, command gate, safe action; the defaults are
in dualarm_sim/settings.py), as `dualarm study` gives them to it and to a headless run.
The default files are the ones dualarm_msgs_util.config names. The URDF paths of the description
are resolved against the working directory, then against dualarm_description's share
folder (where colcon installs `config/` and `urdf/`), so the defaults below work from any
directory. Only executables declared in the packages' setup.py entry points are
started (tests/packaging checks this).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

from dualarm_msgs_util.config import (
    DEFAULT_CONTROLLER_FILE,
    DEFAULT_DESCRIPTION_FILE,
    DEFAULT_SCENARIO_FILE,
    DEFAULT_SIMULATOR_FILE,
)

SHARE = FindPackageShare("dualarm_description")


def shared(relative: str) -> PathJoinSubstitution:
    """A default file (relative to the share folder) in dualarm_description's share."""
    return PathJoinSubstitution([SHARE, *relative.split("/")])


ARGUMENTS = [
    ("law", "proposed", "control law: proposed, ssmc or ctc"),
    ("mode", "lockstep", "simulator timing: realtime (wall clock) or lockstep (deterministic)"),
    ("scenario_file", shared(DEFAULT_SCENARIO_FILE),
     "scenario parameter file (reference, friction, fault phases)"),
    ("description_file", shared(DEFAULT_DESCRIPTION_FILE),
     "dual-arm description parameter file (arms, bases, plant scaling)"),
    ("controller_file", shared(DEFAULT_CONTROLLER_FILE),
     "controller parameter file: gains, and the graph's control rate (its /** rate_hz)"),
    ("simulator_file", shared(DEFAULT_SIMULATOR_FILE),
     "simulator parameter file: the settings that differ from dualarm_sim/settings.py "
     "(sub-step, command gate, safe action)"),
    ("use_sim_time", "true", "controller and scenario follow the simulator's /clock"),
    ("with_controller", "true", "start our controller (false: drive the plant yourself)"),
    ("record", "false", "record the graph topics to a rosbag2 bag"),
    ("bag", "dualarm_bag", "bag folder written by the recorder"),
    ("storage", "mcap", "bag storage: mcap (Jazzy default) or sqlite3"),
]


def arg(name: str, value_type: type = str) -> ParameterValue:
    """A launch argument as a parameter of a fixed type (never YAML-guessed)."""
    return ParameterValue(LaunchConfiguration(name), value_type=value_type)


def generate_launch_description() -> LaunchDescription:
    """Declare the arguments, then the four nodes."""
    declared = [DeclareLaunchArgument(name, default_value=default, description=doc)
                for name, default, doc in ARGUMENTS]
    # Parameter files: ROS loads each into the nodes it is listed for.
    description = LaunchConfiguration("description_file")
    timeline = LaunchConfiguration("scenario_file")
    control = LaunchConfiguration("controller_file")
    settings = LaunchConfiguration("simulator_file")
    simulator = Node(
        package="dualarm_sim", executable="simulator", name="simulator", output="screen",
        parameters=[description, control, timeline, settings, {
            "mode": arg("mode"),
        }])
    controller = Node(
        package="dualarm_controller", executable="controller", name="controller",
        output="screen", condition=IfCondition(LaunchConfiguration("with_controller")),
        parameters=[description, control, timeline, {
            "law": arg("law"),
            "use_sim_time": arg("use_sim_time", bool),
        }])
    scenario = Node(
        package="dualarm_sim", executable="scenario", name="scenario", output="screen",
        parameters=[description, timeline, {
            "use_sim_time": arg("use_sim_time", bool),
        }])
    # The recorder takes command-line options (it is also `dualarm record`), not parameters.
    recorder = Node(
        package="dualarm_msgs_util", executable="recorder", name="recorder", output="screen",
        condition=IfCondition(LaunchConfiguration("record")),
        arguments=["--out", LaunchConfiguration("bag"),
                   "--storage", LaunchConfiguration("storage"),
                   "--description", LaunchConfiguration("description_file")])
    return LaunchDescription([*declared, simulator, controller, scenario, recorder])
