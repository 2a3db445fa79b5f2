<?xml version="1.0"?>
<!-- Simplified CB humanoid (Morimoto et al., ICRA 2008, Fig. 1 right).
     1.59 m tall with straight legs, 95 kg, like CB (Cheng et al., Adv. Robotics 2007).
     Every number is documented in assets/README.md ("chosen here" unless a source is given).
     Two-axis hips and ankles are chains of revolute joints through small links
     (rapier multibodies reject joints with two free angular axes).
     Axes: x forward, y left, z up; all pitch joints turn about +y, all roll joints about +x. -->
<robot name="cb_biped">
  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <mass value="66.0"/>
      <inertia ixx="2.692800" ixy="0" ixz="0" iyy="2.323750" iyz="0" izz="1.056550"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.355" rpy="0 0 0"/>
      <geometry><box size="0.25 0.36 0.71"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.355" rpy="0 0 0"/>
      <geometry><box size="0.25 0.36 0.71"/></geometry>
    </collision>
  </link>
  <link name="r_hip_roll_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.002000" ixy="0" ixz="0" iyy="0.002000" iyz="0" izz="0.002000"/>
    </inertial>
  </link>
  <joint name="r_hip_roll" type="revolute">
    <parent link="torso"/><child link="r_hip_roll_link"/>
    <origin xyz="0 -0.13 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="300" velocity="6"/>
  </joint>
  <link name="r_thigh">
    <inertial>
      <origin xyz="0 0 -0.17" rpy="0 0 0"/>
      <mass value="7.0"/>
      <inertia ixx="0.100392" ixy="0" ixz="0" iyy="0.100392" iyz="0" izz="0.014117"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <geometry><box size="0.11 0.11 0.4"/></geometry>
    </visual>
  </link>
  <joint name="r_hip_pitch" type="revolute">
    <parent link="r_hip_roll_link"/><child link="r_thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="0.5" effort="300" velocity="6"/>
  </joint>
  <link name="r_shank">
    <inertial>
      <origin xyz="0 0 -0.17" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.056033" ixy="0" ixz="0" iyy="0.056033" iyz="0" izz="0.005400"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <geometry><box size="0.09 0.09 0.4"/></geometry>
    </visual>
  </link>
  <joint name="r_knee_pitch" type="revolute">
    <parent link="r_thigh"/><child link="r_shank"/>
    <origin xyz="0 0 -0.40" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="0.0" upper="2.2" effort="300" velocity="6"/>
  </joint>
  <link name="r_ankle_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.001000" ixy="0" ixz="0" iyy="0.001000" iyz="0" izz="0.001000"/>
    </inertial>
  </link>
  <joint name="r_ankle_pitch" type="revolute">
    <parent link="r_shank"/><child link="r_ankle_link"/>
    <origin xyz="0 0 -0.40" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.9" upper="0.7" effort="200" velocity="6"/>
  </joint>
  <link name="r_foot">
    <inertial>
      <origin xyz="0.03 0 -0.055" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.002817" ixy="0" ixz="0" iyy="0.010017" iyz="0" izz="0.012000"/>
    </inertial>
    <visual>
      <origin xyz="0.03 0 -0.055" rpy="0 0 0"/>
      <geometry><box size="0.24 0.12 0.05"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.03 0 -0.055" rpy="0 0 0"/>
      <geometry><box size="0.24 0.12 0.05"/></geometry>
    </collision>
  </link>
  <joint name="r_ankle_roll" type="revolute">
    <parent link="r_ankle_link"/><child link="r_foot"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="200" velocity="6"/>
  </joint>
  <link name="l_hip_roll_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.002000" ixy="0" ixz="0" iyy="0.002000" iyz="0" izz="0.002000"/>
    </inertial>
  </link>
  <joint name="l_hip_roll" type="revolute">
    <parent link="torso"/><child link="l_hip_roll_link"/>
    <origin xyz="0 0.13 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="300" velocity="6"/>
  </joint>
  <link name="l_thigh">
    <inertial>
      <origin xyz="0 0 -0.17" rpy="0 0 0"/>
      <mass value="7.0"/>
      <inertia ixx="0.100392" ixy="0" ixz="0" iyy="0.100392" iyz="0" izz="0.014117"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <geometry><box size="0.11 0.11 0.4"/></geometry>
    </visual>
  </link>
  <joint name="l_hip_pitch" type="revolute">
    <parent link="l_hip_roll_link"/><child link="l_thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="0.5" effort="300" velocity="6"/>
  </joint>
  <link name="l_shank">
    <inertial>
      <origin xyz="0 0 -0.17" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.056033" ixy="0" ixz="0" iyy="0.056033" iyz="0" izz="0.005400"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.2" rpy="0 0 0"/>
      <geometry><box size="0.09 0.09 0.4"/></geometry>
    </visual>
  </link>
  <joint name="l_knee_pitch" type="revolute">
    <parent link="l_thigh"/><child link="l_shank"/>
    <origin xyz="0 0 -0.40" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="0.0" upper="2.2" effort="300" velocity="6"/>
  </joint>
  <link name="l_ankle_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.001000" ixy="0" ixz="0" iyy="0.001000" iyz="0" izz="0.001000"/>
    </inertial>
  </link>
  <joint name="l_ankle_pitch" type="revolute">
    <parent link="l_shank"/><child link="l_ankle_link"/>
    <origin xyz="0 0 -0.40" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.9" upper="0.7" effort="200" velocity="6"/>
  </joint>
  <link name="l_foot">
    <inertial>
      <origin xyz="0.03 0 -0.055" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.002817" ixy="0" ixz="0" iyy="0.010017" iyz="0" izz="0.012000"/>
    </inertial>
    <visual>
      <origin xyz="0.03 0 -0.055" rpy="0 0 0"/>
      <geometry><box size="0.24 0.12 0.05"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.03 0 -0.055" rpy="0 0 0"/>
      <geometry><box size="0.24 0.12 0.05"/></geometry>
    </collision>
  </link>
  <joint name="l_ankle_roll" type="revolute">
    <parent link="l_ankle_link"/><child link="l_foot"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="200" velocity="6"/>
  </joint>
</robot>
