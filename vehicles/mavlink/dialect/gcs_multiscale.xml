<?xml version="1.0"?>
<!--
  The project dialect: ArduPilot's ardupilotmega.xml (MAVLink common.xml plus what ArduPilot speaks beyond it:
  FENCE_POINT, its legacy fence, EKF_STATUS_REPORT, ...) plus the one message the project needs that pymavlink 2.4.x
  does not ship, upstream MAVLink's TARGET_RELATIVE (id 511, development.xml) and its TARGET_OBS_FRAME enum.
  Field names, types and order are exactly upstream's, so the wire format (length 71, CRC extra 28) is the
  same and the dialect can be dropped for upstream's once pymavlink bundles it.
  Generated into a cache directory by vehicles.dialect.load(); the generated code is never committed.
-->
<mavlink>
  <include>ardupilotmega.xml</include>
  <dialect>0</dialect>
  <enums>
    <enum name="TARGET_OBS_FRAME">
      <description>The frame of a target observation from an onboard sensor.</description>
      <entry value="0" name="TARGET_OBS_FRAME_LOCAL_NED">
        <description>NED local tangent frame (x: North, y: East, z: Down) with origin fixed relative to earth.</description>
      </entry>
      <entry value="1" name="TARGET_OBS_FRAME_BODY_FRD">
        <description>FRD local frame aligned to the vehicle's attitude (x: Forward, y: Right, z: Down) with an origin that travels with vehicle.</description>
      </entry>
      <entry value="2" name="TARGET_OBS_FRAME_LOCAL_OFFSET_NED">
        <description>NED local tangent frame (x: North, y: East, z: Down) with an origin that travels with vehicle.</description>
      </entry>
      <entry value="3" name="TARGET_OBS_FRAME_OTHER">
        <description>Other sensor frame for target observations neither in local NED nor in body FRD.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="511" name="TARGET_RELATIVE">
      <description>The location of a target measured by MAV's onboard sensors.</description>
      <field type="uint64_t" name="timestamp" units="us">Timestamp (UNIX epoch time)</field>
      <field type="uint8_t" name="id">The ID of the target if multiple targets are present</field>
      <field type="uint8_t" name="frame" enum="TARGET_OBS_FRAME">Coordinate frame used for following fields.</field>
      <field type="float" name="x" units="m">X Position of the target in TARGET_OBS_FRAME</field>
      <field type="float" name="y" units="m">Y Position of the target in TARGET_OBS_FRAME</field>
      <field type="float" name="z" units="m">Z Position of the target in TARGET_OBS_FRAME</field>
      <field type="float[3]" name="pos_std" units="m">Standard deviation of the target's position in TARGET_OBS_FRAME</field>
      <field type="float" name="yaw_std" units="rad">Standard deviation of the target's orientation in TARGET_OBS_FRAME</field>
      <field type="float[4]" name="q_target">Quaternion of the target's orientation from the target's frame to the TARGET_OBS_FRAME (w, x, y, z order, zero-rotation is 1, 0, 0, 0)</field>
      <field type="float[4]" name="q_sensor">Quaternion of the sensor's orientation from TARGET_OBS_FRAME to vehicle-carried NED. (Ignored if set to (0,0,0,0)) (w, x, y, z order, zero-rotation is 1, 0, 0, 0)</field>
      <field type="uint8_t" name="type" enum="LANDING_TARGET_TYPE">Type of target</field>
    </message>
  </messages>
</mavlink>
