<?xml version="1.0"?>
<!-- Fetch-like mobile manipulator for planguard, written from the published facts in
     /work/shared/reference/fetch.md (offsets, axes, limits, masses). Collision shapes are
     simple boxes and cylinders. The simulator reads: the chain base_link -> gripper_link
     (one prismatic torso joint followed by seven revolute/continuous arm joints) and the two
     prismatic finger joints whose parent is gripper_link. -->
<robot name="fetch">
  <link name="base_link">
    <inertial><origin xyz="0 0 0.15" rpy="0 0 0"/><mass value="70.0"/>
      <inertia ixx="1.5" ixy="0" ixz="0" iyy="1.5" iyz="0" izz="2.5"/></inertial>
    <collision><origin xyz="0 0 0.18" rpy="0 0 0"/><geometry><cylinder radius="0.28" length="0.36"/></geometry></collision>
  </link>
  <link name="torso_lift_link">
    <inertial><origin xyz="-0.0013 -0.0009 0.29" rpy="0 0 0"/><mass value="10.8"/>
      <inertia ixx="0.33" ixy="0" ixz="0" iyy="0.34" iyz="0" izz="0.1"/></inertial>
    <collision><origin xyz="0 0 0.2" rpy="0 0 0"/><geometry><box size="0.2 0.3 0.6"/></geometry></collision>
  </link>
  <link name="shoulder_pan_link">
    <inertial><origin xyz="0.0927 -0.0056 0.0564" rpy="0 0 0"/><mass value="2.56"/>
      <inertia ixx="0.0043" ixy="0" ixz="0" iyy="0.0087" iyz="0" izz="0.0087"/></inertial>
    <collision><origin xyz="0.06 0 0.03" rpy="0 0 0"/><geometry><box size="0.16 0.12 0.12"/></geometry></collision>
  </link>
  <link name="shoulder_lift_link">
    <inertial><origin xyz="0.1432 0.0072 -0.0001" rpy="0 0 0"/><mass value="2.66"/>
      <inertia ixx="0.0028" ixy="0" ixz="0" iyy="0.0111" iyz="0" izz="0.0112"/></inertial>
    <collision><origin xyz="0.11 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.055" length="0.22"/></geometry></collision>
  </link>
  <link name="upperarm_roll_link">
    <inertial><origin xyz="0.1165 0.0014 0" rpy="0 0 0"/><mass value="2.33"/>
      <inertia ixx="0.0019" ixy="0" ixz="0" iyy="0.0045" iyz="0" izz="0.0047"/></inertial>
    <collision><origin xyz="0.066 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.05" length="0.133"/></geometry></collision>
  </link>
  <link name="elbow_flex_link">
    <inertial><origin xyz="0.1279 0.0073 0" rpy="0 0 0"/><mass value="2.13"/>
      <inertia ixx="0.0024" ixy="0" ixz="0" iyy="0.0082" iyz="0" izz="0.0084"/></inertial>
    <collision><origin xyz="0.1 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.05" length="0.197"/></geometry></collision>
  </link>
  <link name="forearm_roll_link">
    <inertial><origin xyz="0.1097 -0.0266 0" rpy="0 0 0"/><mass value="1.66"/>
      <inertia ixx="0.0016" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.0035"/></inertial>
    <collision><origin xyz="0.062 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.045" length="0.1245"/></geometry></collision>
  </link>
  <link name="wrist_flex_link">
    <inertial><origin xyz="0.0882 0.0009 -0.0001" rpy="0 0 0"/><mass value="1.73"/>
      <inertia ixx="0.0018" ixy="0" ixz="0" iyy="0.0042" iyz="0" izz="0.0042"/></inertial>
    <collision><origin xyz="0.07 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.045" length="0.1385"/></geometry></collision>
  </link>
  <link name="wrist_roll_link">
    <inertial><origin xyz="0.0095 0.0004 -0.0002" rpy="0 0 0"/><mass value="0.14"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
    <collision><origin xyz="0.03 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.04" length="0.06"/></geometry></collision>
  </link>
  <link name="gripper_link">
    <inertial><origin xyz="-0.09 -0.0001 -0.0017" rpy="0 0 0"/><mass value="1.52"/>
      <inertia ixx="0.0013" ixy="0" ixz="0" iyy="0.0019" iyz="0" izz="0.0024"/></inertial>
    <!-- palm: the block behind the fingers; its front face is 3 cm behind gripper_link -->
    <collision><origin xyz="-0.065 0 0" rpy="0 0 0"/><geometry><box size="0.07 0.12 0.06"/></geometry></collision>
  </link>
  <link name="r_gripper_finger_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.8"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/></inertial>
    <!-- pad: 3.18 cm thick, centred on the link origin, so its inner face is at the joint value -->
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><box size="0.05 0.0318 0.03"/></geometry></collision>
  </link>
  <link name="l_gripper_finger_link">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.8"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0002"/></inertial>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><box size="0.05 0.0318 0.03"/></geometry></collision>
  </link>

  <joint name="torso_lift_joint" type="prismatic">
    <origin xyz="-0.086875 0 0.37743" rpy="0 0 0"/><parent link="base_link"/><child link="torso_lift_link"/>
    <axis xyz="0 0 1"/><limit lower="0" upper="0.386" effort="450" velocity="0.1"/>
  </joint>
  <joint name="shoulder_pan_joint" type="revolute">
    <origin xyz="0.119525 0 0.34858" rpy="0 0 0"/><parent link="torso_lift_link"/><child link="shoulder_pan_link"/>
    <axis xyz="0 0 1"/><limit lower="-1.6056" upper="1.6056" effort="33.82" velocity="1.256"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <origin xyz="0.117 0 0.06" rpy="0 0 0"/><parent link="shoulder_pan_link"/><child link="shoulder_lift_link"/>
    <axis xyz="0 1 0"/><limit lower="-1.221" upper="1.518" effort="131.76" velocity="1.454"/>
  </joint>
  <joint name="upperarm_roll_joint" type="continuous">
    <origin xyz="0.219 0 0" rpy="0 0 0"/><parent link="shoulder_lift_link"/><child link="upperarm_roll_link"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="0" effort="76.94" velocity="1.571"/>
  </joint>
  <joint name="elbow_flex_joint" type="revolute">
    <origin xyz="0.133 0 0" rpy="0 0 0"/><parent link="upperarm_roll_link"/><child link="elbow_flex_link"/>
    <axis xyz="0 1 0"/><limit lower="-2.251" upper="2.251" effort="66.18" velocity="1.521"/>
  </joint>
  <joint name="forearm_roll_joint" type="continuous">
    <origin xyz="0.197 0 0" rpy="0 0 0"/><parent link="elbow_flex_link"/><child link="forearm_roll_link"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="0" effort="29.35" velocity="1.571"/>
  </joint>
  <joint name="wrist_flex_joint" type="revolute">
    <origin xyz="0.1245 0 0" rpy="0 0 0"/><parent link="forearm_roll_link"/><child link="wrist_flex_link"/>
    <axis xyz="0 1 0"/><limit lower="-2.16" upper="2.16" effort="25.7" velocity="2.268"/>
  </joint>
  <joint name="wrist_roll_joint" type="continuous">
    <origin xyz="0.1385 0 0" rpy="0 0 0"/><parent link="wrist_flex_link"/><child link="wrist_roll_link"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="0" effort="7.36" velocity="2.268"/>
  </joint>
  <joint name="gripper_axis" type="fixed">
    <origin xyz="0.16645 0 0" rpy="0 0 0"/><parent link="wrist_roll_link"/><child link="gripper_link"/>
  </joint>
  <joint name="r_gripper_finger_joint" type="prismatic">
    <origin xyz="0 0.0159 0" rpy="0 0 0"/><parent link="gripper_link"/><child link="r_gripper_finger_link"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.05" effort="60" velocity="0.05"/>
  </joint>
  <joint name="l_gripper_finger_joint" type="prismatic">
    <origin xyz="0 -0.0159 0" rpy="0 0 0"/><parent link="gripper_link"/><child link="l_gripper_finger_link"/>
    <axis xyz="0 -1 0"/><limit lower="0" upper="0.05" effort="60" velocity="0.05"/>
  </joint>
</robot>
