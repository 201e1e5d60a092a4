<?xml version="1.0"?>
<!-- A small user-style arm for qverify's URDF path: revolute, continuous, prismatic and fixed
     joints, rotated joint origins, off-centre inertials, and a side branch (a camera) that is
     not part of the chain to the tool. Written by the qverify team as a test fixture. -->
<robot name="rrpr_arm">
  <link name="world_plate"/>
  <link name="pedestal">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.02"/>
    </inertial>
  </link>
  <joint name="plate_to_pedestal" type="fixed">
    <parent link="world_plate"/>
    <child link="pedestal"/>
    <origin xyz="0.1 -0.05 0.02" rpy="0 0 0.3"/>
  </joint>
  <link name="shoulder">
    <inertial>
      <origin xyz="0.02 0.01 0.08" rpy="0.1 0.2 0.3"/>
      <mass value="3.2"/>
      <inertia ixx="0.03" ixy="0.001" ixz="-0.002" iyy="0.025" iyz="0.0015" izz="0.018"/>
    </inertial>
  </link>
  <joint name="yaw" type="revolute">
    <parent link="pedestal"/>
    <child link="shoulder"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="80" velocity="3"/>
  </joint>
  <link name="upper_arm">
    <inertial>
      <origin xyz="0.15 0 0.01" rpy="0 0 0"/>
      <mass value="2.1"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.021"/>
    </inertial>
  </link>
  <joint name="pitch" type="continuous">
    <parent link="shoulder"/>
    <child link="upper_arm"/>
    <origin xyz="0.03 0 0.12" rpy="1.5707963267948966 0 0.2"/>
    <axis xyz="0 0 1"/>
    <limit effort="60" velocity="3"/>
  </joint>
  <link name="elbow_bracket">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0003"/>
    </inertial>
  </link>
  <joint name="bracket_weld" type="fixed">
    <parent link="upper_arm"/>
    <child link="elbow_bracket"/>
    <origin xyz="0.3 0 0" rpy="0 -0.4 0"/>
  </joint>
  <link name="slider">
    <inertial>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <mass value="1.1"/>
      <inertia ixx="0.003" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.0005"/>
    </inertial>
  </link>
  <joint name="extend" type="prismatic">
    <parent link="elbow_bracket"/>
    <child link="slider"/>
    <origin xyz="0.02 0 0" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.1" upper="0.25" effort="200" velocity="0.5"/>
  </joint>
  <link name="wrist">
    <inertial>
      <origin xyz="0 0.01 0.02" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0006" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <joint name="roll" type="revolute">
    <parent link="slider"/>
    <child link="wrist"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0.6 0 0.8"/>
    <limit lower="-3" upper="3" effort="10" velocity="5"/>
  </joint>
  <link name="tool_flange"/>
  <joint name="flange_weld" type="fixed">
    <parent link="wrist"/>
    <child link="tool_flange"/>
    <origin xyz="0 0 0.07" rpy="0.3 0 0"/>
  </joint>
  <link name="camera">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <joint name="camera_mount" type="fixed">
    <parent link="shoulder"/>
    <child link="camera"/>
    <origin xyz="0 0.05 0.1" rpy="0 0 0"/>
  </joint>
</robot>
