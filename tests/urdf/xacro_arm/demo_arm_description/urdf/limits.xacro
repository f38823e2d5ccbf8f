<?xml version="1.0"?>
<!-- Joint limits of the demo arm, included through $(find demo_arm_description): the package is
     found from the package.xml above this folder, with no -\-package-dir. -->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:property name="effort" value="40.0"/>
</robot>
