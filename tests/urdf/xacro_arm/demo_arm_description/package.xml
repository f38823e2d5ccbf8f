<?xml version="1.0"?>
<package format="2">
  <name>demo_arm_description</name>
  <version>0.1.0</version>
  <description>robopid test fixture: a small xacro arm in the layout of a ROS description package</description>
  <maintainer email="dev@robopid.invalid">robopid developers</maintainer>
  <license>MIT</license>
</package>
