<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>yumi_description</name>
  <version>0.1.0</version>
  <description>The ABB YuMi (IRB 14000) with SmartGrippers, a Kinect v2 mount and a table, as dmg models it.</description>
  <maintainer email="dev@dmg.invalid">dmg developers</maintainer>
  <license>BSD-3-Clause</license>
  <exec_depend>urdf</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
