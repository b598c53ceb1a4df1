<?xml version="1.0"?>
<robot name="column_robot">
  <link name="base_link"/>
  <link name="slew_link"/>
  <link name="column_base"/>
  <link name="column_middle"/>
  <link name="column_top"/>
  <link name="boom_link"/>
  <link name="boom_tip"/>
  <link name="level_link"/>
  <link name="wrist_link"/>
  <link name="tool0"/>
  <joint name="slew_joint" type="revolute">
    <parent link="base_link"/>
    <child link="slew_link"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" effort="1" velocity="1"/>
  </joint>
  <joint name="column_prismatic_joint" type="prismatic">
    <parent link="slew_link"/>
    <child link="column_base"/>
    <origin xyz="0.1 0 0.3" rpy="0 0 0.2"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.2" effort="1" velocity="1"/>
  </joint>
  <joint name="column_middle_joint" type="prismatic">
    <parent link="column_base"/>
    <child link="column_middle"/>
    <origin xyz="0 0.02 0.5" rpy="0.003 -0.002 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.0" effort="1" velocity="1"/>
    <mimic joint="column_prismatic_joint" multiplier="0.8" offset="0.05"/>
  </joint>
  <joint name="column_top_joint" type="prismatic">
    <parent link="column_middle"/>
    <child link="column_top"/>
    <origin xyz="0.01 0 0.4" rpy="0.01 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.1" upper="0.8" effort="1" velocity="1"/>
    <mimic joint="column_prismatic_joint" multiplier="0.6" offset="-0.02"/>
  </joint>
  <joint name="boom_joint" type="revolute">
    <parent link="column_top"/>
    <child link="boom_link"/>
    <origin xyz="0 0 0.2" rpy="0 0 0.3"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="1" velocity="1"/>
  </joint>
  <joint name="boom_tip_joint" type="fixed">
    <parent link="boom_link"/>
    <child link="boom_tip"/>
    <origin xyz="1.5 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="level_joint" type="revolute">
    <parent link="boom_tip"/>
    <child link="level_link"/>
    <origin xyz="0 0 0" rpy="0.004 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
    <mimic joint="boom_joint" multiplier="-1" offset="0.1"/>
  </joint>
  <joint name="wrist_joint" type="revolute">
    <parent link="level_link"/>
    <child link="wrist_link"/>
    <origin xyz="0.2 0 -0.1" rpy="0 0.4 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="wrist_link"/>
    <child link="tool0"/>
    <origin xyz="0.15 0.02 -0.05" rpy="0.1 0.2 0.3"/>
  </joint>
</robot>
