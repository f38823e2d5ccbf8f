<?xml version="1.0"?>
<package format="2">
  <name>demo_tools</name>
  <version>0.1.0</version>
  <description>robopid test fixture: a tool macro in a second package</description>
  <maintainer email="dev@robopid.invalid">robopid developers</maintainer>
  <license>MIT</license>
</package>
