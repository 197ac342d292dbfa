<?xml version="1.0"?>
<!-- Mitsubishi PA10-6C, built from the manufacturer's link lengths (base to shoulder 0.317 m,
     upper arm 0.450 m, forearm 0.480 m, wrist to flange 0.070 m; 1.317 m in all), the software
     joint limits and velocity limits of Jockel (2009), Table 4.1, and a 0.10 m stylus tool.
     Zero configuration: the arm points straight up (a singular pose). Masses total about 39 kg
     (manufacturer: 39 kg); inertias are those of solid cylinders. Generated; see docs/kinematics.md. -->
<robot name="pa10_6c">
 <material name="white"><color rgba="0.92 0.92 0.9 1"/></material>
 <link name="base_link">
  <inertial><origin xyz="0 0 0.0250"/><mass value="8.0"/><inertia ixx="0.030467" ixy="0" ixz="0" iyy="0.030467" iyz="0" izz="0.057600"/></inertial>
  <visual><origin xyz="0 0 0.0250"/><geometry><cylinder radius="0.12" length="0.05"/></geometry><material name="base_link_mat"><color rgba="0.25 0.25 0.28 1"/></material></visual>
  <collision><origin xyz="0 0 0.0250"/><geometry><cylinder radius="0.1080" length="0.0450"/></geometry></collision>
 </link>
 <link name="s1_link">
  <inertial><origin xyz="0 0 0.1585"/><mass value="9.0"/><inertia ixx="0.097867" ixy="0" ixz="0" iyy="0.097867" iyz="0" izz="0.045000"/></inertial>
  <visual><origin xyz="0 0 0.1585"/><geometry><cylinder radius="0.1" length="0.317"/></geometry><material name="s1_link_mat"><color rgba="0.92 0.92 0.9 1"/></material></visual>
  <collision><origin xyz="0 0 0.1585"/><geometry><cylinder radius="0.0900" length="0.2853"/></geometry></collision>
 </link>
 <link name="s2_link">
  <inertial><origin xyz="0 0 0.2250"/><mass value="8.5"/><inertia ixx="0.155391" ixy="0" ixz="0" iyy="0.155391" iyz="0" izz="0.023906"/></inertial>
  <visual><origin xyz="0 0 0.2250"/><geometry><cylinder radius="0.075" length="0.45"/></geometry><material name="s2_link_mat"><color rgba="0.92 0.92 0.9 1"/></material></visual>
  <collision><origin xyz="0 0 0.2250"/><geometry><cylinder radius="0.0675" length="0.4050"/></geometry></collision>
 </link>
 <link name="e1_link">
  <inertial><origin xyz="0 0 0.1200"/><mass value="5.0"/><inertia ixx="0.029281" ixy="0" ixz="0" iyy="0.029281" iyz="0" izz="0.010563"/></inertial>
  <visual><origin xyz="0 0 0.1200"/><geometry><cylinder radius="0.065" length="0.24"/></geometry><material name="e1_link_mat"><color rgba="0.92 0.92 0.9 1"/></material></visual>
  <collision><origin xyz="0 0 0.1200"/><geometry><cylinder radius="0.0585" length="0.2160"/></geometry></collision>
 </link>
 <link name="e2_link">
  <inertial><origin xyz="0 0 0.1200"/><mass value="4.0"/><inertia ixx="0.022225" ixy="0" ixz="0" iyy="0.022225" iyz="0" izz="0.006050"/></inertial>
  <visual><origin xyz="0 0 0.1200"/><geometry><cylinder radius="0.055" length="0.24"/></geometry><material name="e2_link_mat"><color rgba="0.92 0.92 0.9 1"/></material></visual>
  <collision><origin xyz="0 0 0.1200"/><geometry><cylinder radius="0.0495" length="0.2160"/></geometry></collision>
 </link>
 <link name="w1_link">
  <inertial><origin xyz="0 0 0.0350"/><mass value="2.5"/><inertia ixx="0.002286" ixy="0" ixz="0" iyy="0.002286" iyz="0" izz="0.002531"/></inertial>
  <visual><origin xyz="0 0 0.0350"/><geometry><cylinder radius="0.045" length="0.07"/></geometry><material name="w1_link_mat"><color rgba="0.3 0.3 0.33 1"/></material></visual>
  <collision><origin xyz="0 0 0.0350"/><geometry><cylinder radius="0.0405" length="0.0630"/></geometry></collision>
 </link>
 <link name="w2_link">
  <inertial><origin xyz="0 0 0.0100"/><mass value="0.8"/><inertia ixx="0.000432" ixy="0" ixz="0" iyy="0.000432" iyz="0" izz="0.000810"/></inertial>
  <visual><origin xyz="0 0 0.0100"/><geometry><cylinder radius="0.045" length="0.02"/></geometry><material name="w2_link_mat"><color rgba="0.3 0.3 0.33 1"/></material></visual>
  <collision><origin xyz="0 0 0.0100"/><geometry><cylinder radius="0.0405" length="0.0180"/></geometry></collision>
 </link>
 <joint name="S1" type="revolute">
  <parent link="base_link"/><child link="s1_link"/><origin xyz="0 0 0.0500" rpy="0 0 0"/><axis xyz="0 0 1"/>
  <limit lower="-3.089233" upper="3.089233" velocity="1.000000" effort="232"/>
  <dynamics damping="0.5" friction="0.0"/>
 </joint>
 <joint name="S2" type="revolute">
  <parent link="s1_link"/><child link="s2_link"/><origin xyz="0 0 0.2670" rpy="0 0 0"/><axis xyz="0 1 0"/>
  <limit lower="-1.117011" upper="2.164208" velocity="1.000000" effort="232"/>
  <dynamics damping="0.5" friction="0.0"/>
 </joint>
 <joint name="E1" type="revolute">
  <parent link="s2_link"/><child link="e1_link"/><origin xyz="0 0 0.4500" rpy="0 0 0"/><axis xyz="0 1 0"/>
  <limit lower="-1.867502" upper="2.757620" velocity="2.000000" effort="100"/>
  <dynamics damping="0.5" friction="0.0"/>
 </joint>
 <joint name="E2" type="revolute">
  <parent link="e1_link"/><child link="e2_link"/><origin xyz="0 0 0.2400" rpy="0 0 0"/><axis xyz="0 0 1"/>
  <limit lower="-4.450590" upper="4.450590" velocity="6.283185" effort="14.5"/>
  <dynamics damping="0.5" friction="0.0"/>
 </joint>
 <joint name="W1" type="revolute">
  <parent link="e2_link"/><child link="w1_link"/><origin xyz="0 0 0.2400" rpy="0 0 0"/><axis xyz="0 1 0"/>
  <limit lower="-2.879793" upper="2.879793" velocity="6.283185" effort="14.5"/>
  <dynamics damping="0.5" friction="0.0"/>
 </joint>
 <joint name="W2" type="revolute">
  <parent link="w1_link"/><child link="w2_link"/><origin xyz="0 0 0.0700" rpy="0 0 0"/><axis xyz="0 0 1"/>
  <limit lower="-4.450590" upper="4.450590" velocity="6.283185" effort="14.5"/>
  <dynamics damping="0.5" friction="0.0"/>
 </joint>
 <link name="tool">
  <inertial><origin xyz="0 0 0.05"/><mass value="0.2"/><inertia ixx="0.000170" ixy="0" ixz="0" iyy="0.000170" iyz="0" izz="0.000010"/></inertial>
  <visual><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.01" length="0.10"/></geometry><material name="tool_mat"><color rgba="0.85 0.35 0.1 1"/></material></visual>
  <collision><origin xyz="0 0 0.055"/><geometry><cylinder radius="0.008" length="0.09"/></geometry></collision>
 </link>
 <joint name="tool_mount" type="fixed"><parent link="w2_link"/><child link="tool"/><origin xyz="0 0 0.0"/></joint>
 <link name="tool_tip">
  <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  <visual><geometry><sphere radius="0.012"/></geometry><material name="tip_mat"><color rgba="0.9 0.1 0.1 1"/></material></visual>
  <collision><geometry><sphere radius="0.012"/></geometry></collision>
 </link>
 <joint name="tool_tip_joint" type="fixed"><parent link="tool"/><child link="tool_tip"/><origin xyz="0 0 0.10"/></joint>
</robot>
