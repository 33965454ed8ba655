<?xml version="1.0"?>
<package format="2">
  <name>uam_drake</name>
  <version>0.1.0</version>
  <description>Models of the unmanned aerial manipulator and its visual target for uam_drake.</description>
  <maintainer email="dev@uam-drake.invalid">uam_drake developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
