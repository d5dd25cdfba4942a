<?xml version="1.0"?>
<!-- Makes models/ the package `grasp_station`: scenarios name our models package://grasp_station/... -->
<package format="2">
  <name>grasp_station</name>
  <version>0.0.0</version>
  <description>The grasp-station's own arm, gripper, table and camera models.</description>
  <maintainer email="none@example.com">grasp-station</maintainer>
  <license>BSD-3-Clause</license>
</package>
