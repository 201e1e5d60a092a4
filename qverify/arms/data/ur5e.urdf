<?xml version="1.0"?>
<!-- UR5e written by qverify.urdf.chain_to_urdf from qverify/arms/ur5e.py; kinematics, masses and centres of mass: Universal Robots DH article; inertias and limits: Universal_Robots_ROS2_Description config/ur5e. -->
<robot name="ur5e" xmlns:drake="http://drake.mit.edu">
  <link name="base">
    <visual name="base_plinth">
      <origin xyz="0 0 -0.018372199999999998" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0734888" length="0.0367444"/></geometry>
      <material name="base_plinth_color"><color rgba="0.55 0.57 0.6 1"/></material>
    </visual>
  </link>
  <link name="world"/>
  <joint name="world_to_base" type="fixed">
    <parent link="world"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0 -0.0019300000000000046 0.13689000000000001" rpy="0 0 0"/>
      <mass value="3.7610000000000001"/>
      <inertia ixx="0.0070020999999999998" ixy="1.0530000000000001e-05" ixz="7.2999999999999767e-07" iyy="0.0065728599999999998" iyz="-0.00049994000000000004" izz="0.0064809100000000003"/>
    </inertial>
    <visual name="link1_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0477677" length="0.110233"/></geometry>
      <material name="link1_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="link1_segment">
      <origin xyz="0 0 0.081250000000000003" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0367444" length="0.1625"/></geometry>
      <material name="link1_segment_color"><color rgba="0.93 0.55 0.14 1"/></material>
    </visual>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" effort="150" velocity="3.1415926535897931"/>
  </joint>
  <transmission name="shoulder_pan_joint_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder_pan_joint">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="shoulder_pan_joint_motor">
      <drake:rotor_inertia value="0"/>
      <drake:gear_ratio value="1"/>
    </actuator>
  </transmission>
  <link name="link2">
    <inertial>
      <origin xyz="-0.21249999999999999 0 0.11336" rpy="0 0 0"/>
      <mass value="8.0579999999999998"/>
      <inertia ixx="0.01505885" ixy="-5.3999999999999998e-05" ixz="5.6300000000000003e-06" iyy="0.33388086" iyz="-1.81e-06" izz="0.33247207000000001"/>
    </inertial>
    <visual name="link2_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0477677" length="0.110233"/></geometry>
      <material name="link2_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="link2_segment">
      <origin xyz="-0.21249999999999999 0 0" rpy="0 -1.5707963267948966 0"/>
      <geometry><cylinder radius="0.0367444" length="0.425"/></geometry>
      <material name="link2_segment_color"><color rgba="0.55 0.57 0.6 1"/></material>
    </visual>
  </link>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.16250000000000001" rpy="1.5707963267948963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" effort="150" velocity="3.1415926535897931"/>
  </joint>
  <transmission name="shoulder_lift_joint_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="shoulder_lift_joint">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="shoulder_lift_joint_motor">
      <drake:rotor_inertia value="0"/>
      <drake:gear_ratio value="1"/>
    </actuator>
  </transmission>
  <link name="link3">
    <inertial>
      <origin xyz="-0.2422 0 0.026499999999999999" rpy="0 0 0"/>
      <mass value="2.8460000000000001"/>
      <inertia ixx="0.0039963200000000003" ixy="-1.365e-05" ixz="0.00137272" iyy="0.078792539999999994" iyz="-6.6000000000000003e-06" izz="0.078485100000000002"/>
    </inertial>
    <visual name="link3_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0477677" length="0.110233"/></geometry>
      <material name="link3_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="link3_segment">
      <origin xyz="-0.1961 0 0" rpy="0 -1.5707963267948966 0"/>
      <geometry><cylinder radius="0.0367444" length="0.3922"/></geometry>
      <material name="link3_segment_color"><color rgba="0.93 0.55 0.14 1"/></material>
    </visual>
  </link>
  <joint name="elbow_joint" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="-0.42499999999999999 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" effort="150" velocity="3.1415926535897931"/>
  </joint>
  <transmission name="elbow_joint_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="elbow_joint">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="elbow_joint_motor">
      <drake:rotor_inertia value="0"/>
      <drake:gear_ratio value="1"/>
    </actuator>
  </transmission>
  <link name="link4">
    <inertial>
      <origin xyz="0 -0.01634 0.13150000000000001" rpy="0 0 0"/>
      <mass value="1.3700000000000001"/>
      <inertia ixx="0.0016549100000000001" ixy="4.3799999999999996e-06" ixz="-2.820000000000001e-06" iyy="0.00126279" iyz="-0.00010156999999999999" izz="0.00135962"/>
    </inertial>
    <visual name="link4_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0477677" length="0.110233"/></geometry>
      <material name="link4_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="link4_segment">
      <origin xyz="0 0 0.066650000000000001" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0367444" length="0.1333"/></geometry>
      <material name="link4_segment_color"><color rgba="0.55 0.57 0.6 1"/></material>
    </visual>
  </link>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="-0.39219999999999999 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" effort="28" velocity="3.1415926535897931"/>
  </joint>
  <transmission name="wrist_1_joint_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="wrist_1_joint">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="wrist_1_joint_motor">
      <drake:rotor_inertia value="0"/>
      <drake:gear_ratio value="1"/>
    </actuator>
  </transmission>
  <link name="link5">
    <inertial>
      <origin xyz="0 0.01634 0.097900000000000001" rpy="0 0 0"/>
      <mass value="1.3"/>
      <inertia ixx="0.0013561700000000001" ixy="4.439999999999999e-06" ixz="2.7400000000000009e-06" iyy="0.00096613999999999999" iyz="5.047999999999993e-05" izz="0.00127827"/>
    </inertial>
    <visual name="link5_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0477677" length="0.110233"/></geometry>
      <material name="link5_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="link5_segment">
      <origin xyz="0 0 0.049849999999999998" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0367444" length="0.0997"/></geometry>
      <material name="link5_segment_color"><color rgba="0.93 0.55 0.14 1"/></material>
    </visual>
  </link>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0.1333" rpy="1.5707963267948963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" effort="28" velocity="3.1415926535897931"/>
  </joint>
  <transmission name="wrist_2_joint_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="wrist_2_joint">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="wrist_2_joint_motor">
      <drake:rotor_inertia value="0"/>
      <drake:gear_ratio value="1"/>
    </actuator>
  </transmission>
  <link name="link6">
    <inertial>
      <origin xyz="0 0 0.098441000000000001" rpy="0 0 0"/>
      <mass value="0.36499999999999999"/>
      <inertia ixx="0.00018694" ixy="5.9999999999999995e-08" ixz="-1.6999999999999999e-07" iyy="0.00018908" iyz="-9.1999999999999998e-07" izz="0.00025755999999999999"/>
    </inertial>
    <visual name="link6_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0477677" length="0.110233"/></geometry>
      <material name="link6_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="link6_segment">
      <origin xyz="0 0 0.049799999999999997" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0367444" length="0.0996"/></geometry>
      <material name="link6_segment_color"><color rgba="0.55 0.57 0.6 1"/></material>
    </visual>
  </link>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0.099699999999999997" rpy="-1.5707963267948963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2831853071795862" upper="6.2831853071795862" effort="28" velocity="3.1415926535897931"/>
  </joint>
  <transmission name="wrist_3_joint_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="wrist_3_joint">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="wrist_3_joint_motor">
      <drake:rotor_inertia value="0"/>
      <drake:gear_ratio value="1"/>
    </actuator>
  </transmission>
  <link name="tool0"/>
  <joint name="tool0_fixed" type="fixed">
    <parent link="link6"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.099599999999999994" rpy="0 0 0"/>
  </joint>
</robot>
