<?xml version="1.0"?>
<!-- Franka Emika Panda written by qverify.urdf.chain_to_urdf from qverify/arms/panda.py; kinematics and limits: Franka FCI documentation; dynamics: Gaz et al., IEEE RA-L 2019. -->
<robot name="panda" xmlns:drake="http://drake.mit.edu">
  <link name="panda_link0">
    <visual name="panda_link0_plinth">
      <origin xyz="0 0 -0.018469672658014843" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0738787" length="0.0369393"/></geometry>
      <material name="panda_link0_plinth_color"><color rgba="0.55 0.57 0.6 1"/></material>
    </visual>
    <visual name="panda_link0_segment">
      <origin xyz="0 0 0.16650000000000001" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0369393" length="0.333"/></geometry>
      <material name="panda_link0_segment_color"><color rgba="0.55 0.57 0.6 1"/></material>
    </visual>
  </link>
  <link name="world"/>
  <joint name="world_to_panda_link0" type="fixed">
    <parent link="world"/>
    <child link="panda_link0"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="panda_link1">
    <inertial>
      <origin xyz="0.003875 0.002081 0" rpy="0 0 0"/>
      <mass value="4.9706840000000003"/>
      <inertia ixx="0.70337000000000005" ixy="-0.00013899999999999999" ixz="0.0067720000000000002" iyy="0.70660999999999996" iyz="0.019168999999999999" izz="0.0091170000000000001"/>
    </inertial>
    <visual name="panda_link1_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0480211" length="0.110818"/></geometry>
      <material name="panda_link1_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
  </link>
  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/>
    <child link="panda_link1"/>
    <origin xyz="0 0 0.33300000000000002" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.1749999999999998"/>
  </joint>
  <transmission name="panda_joint1_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint1">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="panda_joint1_motor">
      <drake:rotor_inertia value="0"/>
      <drake:gear_ratio value="1"/>
    </actuator>
  </transmission>
  <link name="panda_link2">
    <inertial>
      <origin xyz="-0.0031410000000000001 -0.028719999999999999 0.0034949999999999998" rpy="0 0 0"/>
      <mass value="0.646926"/>
      <inertia ixx="0.0079620000000000003" ixy="-0.0039249999999999997" ixz="0.010253999999999999" iyy="0.02811" iyz="0.00070399999999999998" izz="0.025995000000000001"/>
    </inertial>
    <visual name="panda_link2_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0480211" length="0.110818"/></geometry>
      <material name="panda_link2_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="panda_link2_segment">
      <origin xyz="0 -0.158 9.6747097132640905e-18" rpy="1.5707963267948963 0 0"/>
      <geometry><cylinder radius="0.0369393" length="0.316"/></geometry>
      <material name="panda_link2_segment_color"><color rgba="0.55 0.57 0.6 1"/></material>
    </visual>
  </link>
  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/>
    <child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7627999999999999" upper="1.7627999999999999" effort="87" velocity="2.1749999999999998"/>
  </joint>
  <transmission name="panda_joint2_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint2">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="panda_joint2_motor">
      <drake:rotor_inertia value="0"/>
      <drake:gear_ratio value="1"/>
    </actuator>
  </transmission>
  <link name="panda_link3">
    <inertial>
      <origin xyz="0.027518000000000001 0.039252000000000002 -0.066502000000000006" rpy="0 0 0"/>
      <mass value="3.2286039999999998"/>
      <inertia ixx="0.037241999999999997" ixy="-0.0047609999999999996" ixz="-0.011396" iyy="0.036155" iyz="-0.012805" izz="0.010829999999999999"/>
    </inertial>
    <visual name="panda_link3_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0480211" length="0.110818"/></geometry>
      <material name="panda_link3_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="panda_link3_segment">
      <origin xyz="0.041250000000000002 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.0369393" length="0.0825"/></geometry>
      <material name="panda_link3_segment_color"><color rgba="0.93 0.55 0.14 1"/></material>
    </visual>
  </link>
  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/>
    <child link="panda_link3"/>
    <origin xyz="0 -0.316 1.9349419426528181e-17" rpy="1.5707963267948963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.1749999999999998"/>
  </joint>
  <transmission name="panda_joint3_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint3">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="panda_joint3_motor">
      <drake:rotor_inertia value="0"/>
      <drake:gear_ratio value="1"/>
    </actuator>
  </transmission>
  <link name="panda_link4">
    <inertial>
      <origin xyz="-0.053170000000000002 0.104419 0.027453999999999999" rpy="0 0 0"/>
      <mass value="3.5878950000000001"/>
      <inertia ixx="0.025853000000000001" ixy="0.007796" ixz="-0.0013320000000000001" iyy="0.019552" iyz="0.0086409999999999994" izz="0.028323000000000001"/>
    </inertial>
    <visual name="panda_link4_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0480211" length="0.110818"/></geometry>
      <material name="panda_link4_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="panda_link4_segment">
      <origin xyz="-0.041250000000000002 0.192 1.1756609271814591e-17" rpy="-1.5707963267948966 -0.21162680876562981 0.21162680876562978"/>
      <geometry><cylinder radius="0.0369393" length="0.392762"/></geometry>
      <material name="panda_link4_segment_color"><color rgba="0.55 0.57 0.6 1"/></material>
    </visual>
  </link>
  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/>
    <child link="panda_link4"/>
    <origin xyz="0.082500000000000004 0 0" rpy="1.5707963267948963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718000000000001" upper="-0.069800000000000001" effort="87" velocity="2.1749999999999998"/>
  </joint>
  <transmission name="panda_joint4_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint4">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="panda_joint4_motor">
      <drake:rotor_inertia value="0"/>
      <drake:gear_ratio value="1"/>
    </actuator>
  </transmission>
  <link name="panda_link5">
    <inertial>
      <origin xyz="-0.011953 0.041064999999999997 -0.038436999999999999" rpy="0 0 0"/>
      <mass value="1.225946"/>
      <inertia ixx="0.035548999999999997" ixy="-0.002117" ixz="-0.0040369999999999998" iyy="0.029474" iyz="0.00022900000000000001" izz="0.0086269999999999993"/>
    </inertial>
    <visual name="panda_link5_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0480211" length="0.110818"/></geometry>
      <material name="panda_link5_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
  </link>
  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/>
    <child link="panda_link5"/>
    <origin xyz="-0.082500000000000004 0.38400000000000001 2.3513218543629182e-17" rpy="-1.5707963267948963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.6099999999999999"/>
  </joint>
  <transmission name="panda_joint5_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint5">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="panda_joint5_motor">
      <drake:rotor_inertia value="0"/>
      <drake:gear_ratio value="1"/>
    </actuator>
  </transmission>
  <link name="panda_link6">
    <inertial>
      <origin xyz="0.060149000000000001 -0.014116999999999999 -0.010517" rpy="0 0 0"/>
      <mass value="1.666555"/>
      <inertia ixx="0.001964" ixy="0.00010900000000000001" ixz="-0.001158" iyy="0.0043540000000000002" iyz="0.00034099999999999999" izz="0.0054330000000000003"/>
    </inertial>
    <visual name="panda_link6_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0480211" length="0.110818"/></geometry>
      <material name="panda_link6_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="panda_link6_segment">
      <origin xyz="0.043999999999999997 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.0369393" length="0.088"/></geometry>
      <material name="panda_link6_segment_color"><color rgba="0.55 0.57 0.6 1"/></material>
    </visual>
  </link>
  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/>
    <child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.017500000000000002" upper="3.7524999999999999" effort="12" velocity="2.6099999999999999"/>
  </joint>
  <transmission name="panda_joint6_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint6">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="panda_joint6_motor">
      <drake:rotor_inertia value="0"/>
      <drake:gear_ratio value="1"/>
    </actuator>
  </transmission>
  <link name="panda_link7">
    <inertial>
      <origin xyz="0.010517 -0.0042519999999999997 0.061596999999999999" rpy="0 0 0"/>
      <mass value="0.73552200000000001"/>
      <inertia ixx="0.012515999999999999" ixy="-0.000428" ixz="-0.001196" iyy="0.010026999999999999" iyz="-0.00074100000000000001" izz="0.0048149999999999998"/>
    </inertial>
    <visual name="panda_link7_joint">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0480211" length="0.110818"/></geometry>
      <material name="panda_link7_joint_color"><color rgba="0.2 0.22 0.25 1"/></material>
    </visual>
    <visual name="panda_link7_segment">
      <origin xyz="0 0 0.053499999999999999" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0369393" length="0.107"/></geometry>
      <material name="panda_link7_segment_color"><color rgba="0.93 0.55 0.14 1"/></material>
    </visual>
  </link>
  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/>
    <child link="panda_link7"/>
    <origin xyz="0.087999999999999995 0 0" rpy="1.5707963267948963 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.6099999999999999"/>
  </joint>
  <transmission name="panda_joint7_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_joint7">
      <hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="panda_joint7_motor">
      <drake:rotor_inertia value="0"/>
      <drake:gear_ratio value="1"/>
    </actuator>
  </transmission>
  <link name="panda_link8"/>
  <joint name="panda_link8_fixed" type="fixed">
    <parent link="panda_link7"/>
    <child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
</robot>
