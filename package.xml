<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>piezo_motor_ros</name>
  <version>0.1.0</version>
  <description>
    Simulated piezoelectric stick-slip (impact) rotary motor for ROS 2: a LuGre-friction
    physics model with a compiled integrator, a simulated device node, a closed-loop position
    controller, recording and analysis tools.
  </description>
  <maintainer email="maintainers@users.noreply.piezomotorros.example">piezo_motor_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- The package has a small C extension (piezo_motor_ros/_stepper.c): building it needs the
       Python headers and setuptools. -->
  <buildtool_depend>python3-setuptools</buildtool_depend>
  <build_depend>python3-dev</build_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Recording needs rosbags (and the tests mcap, mcap-ros2-support), from pip (README, "ROS
       route"). rosbags has only a pip rosdep key, python3-rosbags-pip: on Ubuntu 24.04 rosdep's
       pip installer stops at PEP 668 unless PIP_BREAK_SYSTEM_PACKAGES=1, and a pip key keeps
       a package off the build farm, so it is not declared; record and analyze say what to
       install when it is missing. -->

  <test_depend>python3-pytest</test_depend>
  <!-- test_colcon_layout.py reads package.xml with catkin_pkg (colcon, which the same tests
       run, comes with ros-dev-tools: README, "ROS route") -->
  <test_depend>python3-catkin-pkg-modules</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
