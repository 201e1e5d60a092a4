<?xml version="1.0"?>
<!-- PUMA 560 written by qverify.urdf.chain_to_urdf from qverify/arms/puma560.py; parameters: Corke & Armstrong-Helouvry (1994), torque limits: Armstrong, Khatib & Burdick (1986), speed limits: Corke (1996), Table 2.21. -->
<robot name="puma560" xmlns:drake="http://drake.mit.edu">
  <link name="base">
    <visual name="base_plinth">
      <origin xyz="0 0 -0.014210237288567216" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0568409" length="0.0284205"/></geometry>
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
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.17499999999999999" ixy="0" ixz="0" iyy="0.17499999999999999" iyz="3.8857805861880476e-17" izz="0.34999999999999998"/>
    </inertial>
    <visual name="link1_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0369466" length="0.0852614"/></geometry>
      <material name="link1_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.7925268031909272" upper="2.7925268031909272" effort="97.599999999999994" velocity="1.9199999999999999"/>
  </joint>
  <transmission name="joint1_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint1">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="joint1_motor">
      <drake:rotor_inertia value="0.00020000000000000001"/>
      <drake:gear_ratio value="-62.6111"/>
    </actuator>
  </transmission>
  <link name="link2">
    <inertial>
      <origin xyz="0.068000000000000005 0.0060000000000000001 0.22750000000000001" rpy="0 0 0"/>
      <mass value="17.399999999999999"/>
      <inertia ixx="0.13" ixy="0" ixz="0" iyy="0.52400000000000002" iyz="0" izz="0.53900000000000003"/>
    </inertial>
    <visual name="link2_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0369466" length="0.0852614"/></geometry>
      <material name="link2_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="link2_segment">
      <origin xyz="0.21590000000000001 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.0284205" length="0.4318"/></geometry>
      <material name="link2_segment_color"><color rgba="0.55 0.57 0.6 1"/></material>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0" rpy="1.5707963267948963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.78539816339744828" upper="3.9269908169872414" effort="186.40000000000001" velocity="1.51"/>
  </joint>
  <transmission name="joint2_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint2">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="joint2_motor">
      <drake:rotor_inertia value="0.00020000000000000001"/>
      <drake:gear_ratio value="107.815"/>
    </actuator>
  </transmission>
  <link name="link3">
    <inertial>
      <origin xyz="0 0.070000000000000007 0.16415000000000002" rpy="0 0 0"/>
      <mass value="4.7999999999999998"/>
      <inertia ixx="0.066000000000000003" ixy="0" ixz="0" iyy="0.02" iyz="-1.4654943925052064e-17" izz="0.085999999999999993"/>
    </inertial>
    <visual name="link3_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0369466" length="0.0852614"/></geometry>
      <material name="link3_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="link3_segment">
      <origin xyz="0.010149999999999999 0 0.075024999999999994" rpy="0 0.13447179528216185 0"/>
      <geometry><cylinder radius="0.0284205" length="0.151417"/></geometry>
      <material name="link3_segment_color"><color rgba="0.93 0.55 0.14 1"/></material>
    </visual>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.43180000000000002 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.9269908169872414" upper="0.78539816339744828" effort="89.400000000000006" velocity="2.3999999999999999"/>
  </joint>
  <transmission name="joint3_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint3">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="joint3_motor">
      <drake:rotor_inertia value="0.00020000000000000001"/>
      <drake:gear_ratio value="-53.706299999999999"/>
    </actuator>
  </transmission>
  <link name="link4">
    <inertial>
      <origin xyz="0 3.4694469519536142e-18 0.45080000000000003" rpy="0 0 0"/>
      <mass value="0.81999999999999995"/>
      <inertia ixx="0.0018" ixy="0" ixz="0" iyy="0.0018" iyz="-1.1102230246251566e-19" izz="0.0012999999999999999"/>
    </inertial>
    <visual name="link4_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0369466" length="0.0852614"/></geometry>
      <material name="link4_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="link4_segment">
      <origin xyz="0 0 0.21590000000000001" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0284205" length="0.4318"/></geometry>
      <material name="link4_segment_color"><color rgba="0.55 0.57 0.6 1"/></material>
    </visual>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.020299999999999999 0 0.15004999999999999" rpy="-1.5707963267948963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.9198621771937625" upper="2.9670597283903604" effort="24.199999999999999" velocity="5.3399999999999999"/>
  </joint>
  <transmission name="joint4_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint4">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="joint4_motor">
      <drake:rotor_inertia value="3.3000000000000003e-05"/>
      <drake:gear_ratio value="76.0364"/>
    </actuator>
  </transmission>
  <link name="link5">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.34000000000000002"/>
      <inertia ixx="0.00029999999999999997" ixy="0" ixz="0" iyy="0.00029999999999999997" iyz="-2.2204460492503141e-20" izz="0.00040000000000000002"/>
    </inertial>
    <visual name="link5_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0369466" length="0.0852614"/></geometry>
      <material name="link5_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0.43180000000000002" rpy="1.5707963267948963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7453292519943295" upper="1.7453292519943295" effort="20.100000000000001" velocity="5.0899999999999999"/>
  </joint>
  <transmission name="joint5_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint5">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="joint5_motor">
      <drake:rotor_inertia value="3.3000000000000003e-05"/>
      <drake:gear_ratio value="71.923000000000002"/>
    </actuator>
  </transmission>
  <link name="link6">
    <inertial>
      <origin xyz="0 0 0.032000000000000001" rpy="0 0 0"/>
      <mass value="0.089999999999999997"/>
      <inertia ixx="0.00014999999999999999" ixy="0" ixz="0" iyy="0.00014999999999999999" iyz="0" izz="4.0000000000000003e-05"/>
    </inertial>
    <visual name="link6_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0369466" length="0.0852614"/></geometry>
      <material name="link6_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.6425758103049164" upper="4.6425758103049164" effort="21.300000000000001" velocity="5.7400000000000002"/>
  </joint>
  <transmission name="joint6_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="joint6">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="joint6_motor">
      <drake:rotor_inertia value="3.3000000000000003e-05"/>
      <drake:gear_ratio value="76.686000000000007"/>
    </actuator>
  </transmission>
</robot>
