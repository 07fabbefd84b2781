<?xml version="1.0"?>
<!--
  ROSflight 2.x firmware MAVLink dialect (MAVLink 1.0 wire format).

  Written for aerolearn from the message definitions the 2.x firmware publishes (release
  v2.0.1; ROSflight's comms/mavlink/rosflight.xml): message ids, names, field order, field
  types and array lengths are the firmware's (they fix the wire layout and the CRC_EXTRA
  bytes, so they must not change); the descriptions are ours.
  tests/aerolearn/links/test_rosflight_sil.py compares the generated module with the
  firmware's own file field by field. The common messages the firmware speaks (HEARTBEAT,
  PARAM_*, ATTITUDE_QUATERNION, RC_CHANNELS, TIMESYNC, STATUSTEXT) are repeated here because
  the dialect is generated stand-alone, without common.xml.

  The 1.x dialect is rosflight_v1.xml; aerolearn/links/rosflight/dialect.py generates both.
-->
<mavlink>
  <version>3</version>
  <enums>
    <enum name="ROSFLIGHT_CMD">
      <description>Commands carried by ROSFLIGHT_CMD.</description>
      <entry value="0" name="ROSFLIGHT_CMD_RC_CALIBRATION"><description>Calibrate the RC trims.</description></entry>
      <entry value="1" name="ROSFLIGHT_CMD_ACCEL_CALIBRATION"><description>Calibrate the accelerometer (vehicle level and still).</description></entry>
      <entry value="2" name="ROSFLIGHT_CMD_GYRO_CALIBRATION"><description>Calibrate the gyro biases.</description></entry>
      <entry value="3" name="ROSFLIGHT_CMD_BARO_CALIBRATION"><description>Zero the barometer at the current height.</description></entry>
      <entry value="4" name="ROSFLIGHT_CMD_AIRSPEED_CALIBRATION"><description>Zero the differential pressure sensor.</description></entry>
      <entry value="5" name="ROSFLIGHT_CMD_READ_PARAMS"><description>Load the parameters from non-volatile memory.</description></entry>
      <entry value="6" name="ROSFLIGHT_CMD_WRITE_PARAMS"><description>Save the parameters to non-volatile memory.</description></entry>
      <entry value="7" name="ROSFLIGHT_CMD_SET_PARAM_DEFAULTS"><description>Reset every parameter to its default.</description></entry>
      <entry value="8" name="ROSFLIGHT_CMD_REBOOT"><description>Restart the board.</description></entry>
      <entry value="9" name="ROSFLIGHT_CMD_REBOOT_TO_BOOTLOADER"><description>Restart into the bootloader.</description></entry>
      <entry value="10" name="ROSFLIGHT_CMD_SEND_VERSION"><description>Answer with ROSFLIGHT_VERSION.</description></entry>
      <entry value="11" name="ROSFLIGHT_CMD_RESET_ORIGIN"><description>Reset the estimator's origin.</description></entry>
      <entry value="12" name="ROSFLIGHT_CMD_SEND_ALL_CONFIG_INFOS"><description>Send every hardware configuration description.</description></entry>
    </enum>
    <enum name="ROSFLIGHT_AUX_CMD_TYPE">
      <description>What an auxiliary output channel drives.</description>
      <entry value="0" name="DISABLED"><description>Channel unused.</description></entry>
      <entry value="1" name="SERVO"><description>A servo.</description></entry>
      <entry value="2" name="MOTOR"><description>A motor.</description></entry>
    </enum>
    <enum name="ROSFLIGHT_CMD_RESPONSE">
      <description>Outcome reported by ROSFLIGHT_CMD_ACK.</description>
      <entry value="0" name="ROSFLIGHT_CMD_FAILED"><description>The command failed or is unknown.</description></entry>
      <entry value="1" name="ROSFLIGHT_CMD_SUCCESS"><description>The command was carried out.</description></entry>
    </enum>
    <enum name="OFFBOARD_CONTROL_MODE">
      <description>How the channels u[] of OFFBOARD_CONTROL are interpreted.</description>
      <entry value="0" name="MODE_PASS_THROUGH"><description>Channels go straight to the mixer.</description></entry>
      <entry value="1" name="MODE_ROLLRATE_PITCHRATE_YAWRATE_THROTTLE"><description>Body rates in rad/s and throttle.</description></entry>
      <entry value="2" name="MODE_ROLL_PITCH_YAWRATE_THROTTLE"><description>Roll and pitch in rad, yaw rate in rad/s, throttle.</description></entry>
      <entry value="3" name="MODE_ROLL_PITCH_YAWRATE_ALTITUDE"><description>Roll, pitch, yaw rate and altitude (not flown by the firmware's offboard path).</description></entry>
      <entry value="4" name="MODE_XVEL_YVEL_YAWRATE_ALTITUDE"><description>Body velocities, yaw rate and altitude (not flown offboard).</description></entry>
      <entry value="5" name="MODE_XPOS_YPOS_YAW_ALTITUDE"><description>Position, yaw and altitude (not flown offboard).</description></entry>
    </enum>
    <enum name="OFFBOARD_CONTROL_IGNORE">
      <description>Bits of OFFBOARD_CONTROL.ignore: a set bit means u[i] is not used.</description>
      <entry value="0x00" name="IGNORE_NONE"><description>Use every channel.</description></entry>
      <entry value="0x01" name="IGNORE_VALUE0"><description>Ignore u[0].</description></entry>
      <entry value="0x02" name="IGNORE_VALUE1"><description>Ignore u[1].</description></entry>
      <entry value="0x04" name="IGNORE_VALUE2"><description>Ignore u[2].</description></entry>
      <entry value="0x08" name="IGNORE_VALUE3"><description>Ignore u[3].</description></entry>
      <entry value="0x10" name="IGNORE_VALUE4"><description>Ignore u[4].</description></entry>
      <entry value="0x20" name="IGNORE_VALUE5"><description>Ignore u[5].</description></entry>
      <entry value="0x40" name="IGNORE_VALUE6"><description>Ignore u[6].</description></entry>
      <entry value="0x80" name="IGNORE_VALUE7"><description>Ignore u[7].</description></entry>
      <entry value="0x100" name="IGNORE_VALUE8"><description>Ignore u[8].</description></entry>
      <entry value="0x200" name="IGNORE_VALUE9"><description>Ignore u[9].</description></entry>
    </enum>
    <enum name="ROSFLIGHT_ERROR_CODE">
      <description>Bits of ROSFLIGHT_STATUS.error_code.</description>
      <entry value="0x00" name="ROSFLIGHT_ERROR_NONE"><description>No error.</description></entry>
      <entry value="0x01" name="ROSFLIGHT_ERROR_INVALID_MIXER"><description>The primary mixer is not valid.</description></entry>
      <entry value="0x02" name="ROSFLIGHT_ERROR_IMU_NOT_RESPONDING"><description>No IMU samples.</description></entry>
      <entry value="0x04" name="ROSFLIGHT_ERROR_RC_LOST"><description>RC signal lost.</description></entry>
      <entry value="0x08" name="ROSFLIGHT_ERROR_UNHEALTHY_ESTIMATOR"><description>Attitude estimator unhealthy.</description></entry>
      <entry value="0x10" name="ROSFLIGHT_ERROR_TIME_GOING_BACKWARDS"><description>The clock went backwards.</description></entry>
      <entry value="0x20" name="ROSFLIGHT_ERROR_UNCALIBRATED_IMU"><description>Accelerometer not calibrated.</description></entry>
      <entry value="0x40" name="ROSFLIGHT_ERROR_BUFFER_OVERRUN"><description>A serial buffer overran.</description></entry>
      <entry value="0x80" name="ROSFLIGHT_ERROR_INVALID_FAILSAFE"><description>The failsafe throttle is not valid.</description></entry>
    </enum>
    <enum name="ROSFLIGHT_RANGE_TYPE">
      <description>Kind of range sensor in SMALL_RANGE.</description>
      <entry value="0" name="ROSFLIGHT_RANGE_SONAR"><description>Ultrasonic sonar.</description></entry>
      <entry value="1" name="ROSFLIGHT_RANGE_LIDAR"><description>Laser range finder.</description></entry>
    </enum>
    <enum name="GNSS_FIX_TYPE">
      <description>Quality of a GNSS solution.</description>
      <entry value="0" name="GNSS_FIX_NO_FIX"><description>No fix.</description></entry>
      <entry value="1" name="GNSS_FIX_DEAD_RECKONING_ONLY"><description>Dead reckoning only.</description></entry>
      <entry value="2" name="GNSS_FIX_2D_FIX"><description>2D fix.</description></entry>
      <entry value="3" name="GNSS_FIX_3D_FIX"><description>3D fix.</description></entry>
      <entry value="4" name="GNSS_FIX_GNSS_PLUS_DEAD_RECKONING"><description>GNSS and dead reckoning.</description></entry>
      <entry value="5" name="GNSS_FIX_TIME_FIX_ONLY"><description>Time only.</description></entry>
    </enum>
    <enum name="MAV_TYPE">
      <description>Vehicle kind in HEARTBEAT (the values the firmware uses).</description>
      <entry value="0" name="MAV_TYPE_GENERIC"><description>Generic.</description></entry>
      <entry value="1" name="MAV_TYPE_FIXED_WING"><description>Fixed wing.</description></entry>
      <entry value="2" name="MAV_TYPE_QUADROTOR"><description>Quadrotor.</description></entry>
    </enum>
    <enum name="MAV_PARAM_TYPE">
      <description>Storage type of a parameter value.</description>
      <entry value="1" name="MAV_PARAM_TYPE_UINT8"><description>uint8.</description></entry>
      <entry value="2" name="MAV_PARAM_TYPE_INT8"><description>int8.</description></entry>
      <entry value="3" name="MAV_PARAM_TYPE_UINT16"><description>uint16.</description></entry>
      <entry value="4" name="MAV_PARAM_TYPE_INT16"><description>int16.</description></entry>
      <entry value="5" name="MAV_PARAM_TYPE_UINT32"><description>uint32.</description></entry>
      <entry value="6" name="MAV_PARAM_TYPE_INT32"><description>int32 (the firmware's integer parameters).</description></entry>
      <entry value="7" name="MAV_PARAM_TYPE_UINT64"><description>uint64.</description></entry>
      <entry value="8" name="MAV_PARAM_TYPE_INT64"><description>int64.</description></entry>
      <entry value="9" name="MAV_PARAM_TYPE_REAL32"><description>32-bit float (the firmware's float parameters).</description></entry>
      <entry value="10" name="MAV_PARAM_TYPE_REAL64"><description>64-bit float.</description></entry>
    </enum>
    <enum name="MAV_SEVERITY">
      <description>Severity of a STATUSTEXT (RFC 5424 levels).</description>
      <entry value="0" name="MAV_SEVERITY_EMERGENCY"><description>Emergency.</description></entry>
      <entry value="1" name="MAV_SEVERITY_ALERT"><description>Alert.</description></entry>
      <entry value="2" name="MAV_SEVERITY_CRITICAL"><description>Critical.</description></entry>
      <entry value="3" name="MAV_SEVERITY_ERROR"><description>Error.</description></entry>
      <entry value="4" name="MAV_SEVERITY_WARNING"><description>Warning.</description></entry>
      <entry value="5" name="MAV_SEVERITY_NOTICE"><description>Notice.</description></entry>
      <entry value="6" name="MAV_SEVERITY_INFO"><description>Information.</description></entry>
      <entry value="7" name="MAV_SEVERITY_DEBUG"><description>Debug.</description></entry>
    </enum>
    <enum name="MAV_VTOL_STATE">
      <description>VTOL state (unused on a multirotor).</description>
      <entry value="0" name="MAV_VTOL_STATE_UNDEFINED"><description>Not a VTOL.</description></entry>
      <entry value="1" name="MAV_VTOL_STATE_TRANSITION_TO_FW"><description>Transition to fixed wing.</description></entry>
      <entry value="2" name="MAV_VTOL_STATE_TRANSITION_TO_MC"><description>Transition to multicopter.</description></entry>
      <entry value="3" name="MAV_VTOL_STATE_MC"><description>Multicopter.</description></entry>
      <entry value="4" name="MAV_VTOL_STATE_FW"><description>Fixed wing.</description></entry>
    </enum>
    <enum name="MAV_COMPONENT">
      <description>Component ids.</description>
      <entry value="0" name="MAV_COMP_ID_ALL"><description>Every component.</description></entry>
      <entry value="1" name="MAV_COMP_ID_AUTOPILOT1"><description>The autopilot.</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="0" name="HEARTBEAT">
      <description>A node is alive; 1 Hz. The board sends autopilot 0 from component 250; the companion must send one before the firmware releases STATUSTEXT.</description>
      <field type="uint8_t" name="type">MAV_TYPE of the sender.</field>
      <field type="uint8_t" name="autopilot">MAV_AUTOPILOT; ROSflight sends 0 (generic).</field>
      <field type="uint8_t" name="base_mode">MAV_MODE_FLAG bits (128 = armed).</field>
      <field type="uint32_t" name="custom_mode">Autopilot-specific mode.</field>
      <field type="uint8_t" name="system_status">MAV_STATE of the sender.</field>
      <field type="uint8_t_mavlink_version" name="mavlink_version">MAVLink version, filled in by the protocol.</field>
    </message>
    <message id="20" name="PARAM_REQUEST_READ">
      <description>Ask for one parameter by name (param_index -1) or by index.</description>
      <field type="uint8_t" name="target_system">Board system id.</field>
      <field type="uint8_t" name="target_component">Board component id.</field>
      <field type="char[16]" name="param_id">Parameter name, NUL-padded.</field>
      <field type="int16_t" name="param_index">Index, or -1 to use param_id.</field>
    </message>
    <message id="21" name="PARAM_REQUEST_LIST">
      <description>Ask for every parameter.</description>
      <field type="uint8_t" name="target_system">Board system id.</field>
      <field type="uint8_t" name="target_component">Board component id.</field>
    </message>
    <message id="22" name="PARAM_VALUE">
      <description>One parameter's value (the answer to a read, a set, or a list).</description>
      <field type="char[16]" name="param_id">Parameter name, NUL-padded.</field>
      <field type="float" name="param_value">Value (an integer parameter is carried as its number, as a float).</field>
      <field type="uint8_t" name="param_type" enum="MAV_PARAM_TYPE">Storage type.</field>
      <field type="uint16_t" name="param_count">How many parameters the board has.</field>
      <field type="uint16_t" name="param_index">Index of this one.</field>
    </message>
    <message id="23" name="PARAM_SET">
      <description>Set one parameter (the board answers with PARAM_VALUE; saved only by WRITE_PARAMS).</description>
      <field type="uint8_t" name="target_system">Board system id.</field>
      <field type="uint8_t" name="target_component">Board component id.</field>
      <field type="char[16]" name="param_id">Parameter name, NUL-padded.</field>
      <field type="float" name="param_value">New value.</field>
      <field type="uint8_t" name="param_type" enum="MAV_PARAM_TYPE">Storage type.</field>
    </message>
    <message id="31" name="ATTITUDE_QUATERNION">
      <description>Attitude estimate of the board, body FRD to NED.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time since boot.</field>
      <field type="float" name="q1">Quaternion w.</field>
      <field type="float" name="q2">Quaternion x.</field>
      <field type="float" name="q3">Quaternion y.</field>
      <field type="float" name="q4">Quaternion z.</field>
      <field type="float" name="rollspeed" units="rad/s">Body roll rate.</field>
      <field type="float" name="pitchspeed" units="rad/s">Body pitch rate.</field>
      <field type="float" name="yawspeed" units="rad/s">Body yaw rate.</field>
    </message>
    <message id="65" name="RC_CHANNELS">
      <description>The RC receiver's channels as pulse widths.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Time since boot.</field>
      <field type="uint8_t" name="chancount">Channels received.</field>
      <field type="uint16_t" name="chan1_raw" units="us">Channel 1.</field>
      <field type="uint16_t" name="chan2_raw" units="us">Channel 2.</field>
      <field type="uint16_t" name="chan3_raw" units="us">Channel 3.</field>
      <field type="uint16_t" name="chan4_raw" units="us">Channel 4.</field>
      <field type="uint16_t" name="chan5_raw" units="us">Channel 5.</field>
      <field type="uint16_t" name="chan6_raw" units="us">Channel 6.</field>
      <field type="uint16_t" name="chan7_raw" units="us">Channel 7.</field>
      <field type="uint16_t" name="chan8_raw" units="us">Channel 8.</field>
      <field type="uint16_t" name="chan9_raw" units="us">Channel 9.</field>
      <field type="uint16_t" name="chan10_raw" units="us">Channel 10.</field>
      <field type="uint16_t" name="chan11_raw" units="us">Channel 11.</field>
      <field type="uint16_t" name="chan12_raw" units="us">Channel 12.</field>
      <field type="uint16_t" name="chan13_raw" units="us">Channel 13.</field>
      <field type="uint16_t" name="chan14_raw" units="us">Channel 14.</field>
      <field type="uint16_t" name="chan15_raw" units="us">Channel 15.</field>
      <field type="uint16_t" name="chan16_raw" units="us">Channel 16.</field>
      <field type="uint16_t" name="chan17_raw" units="us">Channel 17.</field>
      <field type="uint16_t" name="chan18_raw" units="us">Channel 18.</field>
      <field type="uint8_t" name="rssi">Signal strength, 255 unknown.</field>
    </message>
    <message id="111" name="TIMESYNC">
      <description>Time synchronisation between board and companion.</description>
      <field type="int64_t" name="tc1">Responder's time (0 in a request), ns.</field>
      <field type="int64_t" name="ts1">Requester's time, ns.</field>
    </message>
    <message id="180" name="OFFBOARD_CONTROL">
      <description>Offboard command from the companion; after OFFBOARD_TIMEOUT without one the RC takes over. In ROLL_PITCH_YAWRATE_THROTTLE u[2] is throttle (scaled by RC_MAX_THR) and u[3..5] roll, pitch, yaw rate.</description>
      <field type="uint8_t" name="mode" enum="OFFBOARD_CONTROL_MODE">How u is interpreted.</field>
      <field type="uint16_t" name="ignore" enum="OFFBOARD_CONTROL_IGNORE">Channels to ignore (bit set = ignore).</field>
      <field type="float[10]" name="u">Control channels.</field>
    </message>
    <message id="181" name="SMALL_IMU">
      <description>IMU sample: specific force and body rates, body FRD.</description>
      <field type="uint64_t" name="time_boot_us" units="us">Measurement time since boot.</field>
      <field type="float" name="xacc" units="m/s/s">Specific force along x.</field>
      <field type="float" name="yacc" units="m/s/s">Specific force along y.</field>
      <field type="float" name="zacc" units="m/s/s">Specific force along z.</field>
      <field type="float" name="xgyro" units="rad/s">Rate about x.</field>
      <field type="float" name="ygyro" units="rad/s">Rate about y.</field>
      <field type="float" name="zgyro" units="rad/s">Rate about z.</field>
      <field type="float" name="temperature" units="K">IMU temperature.</field>
    </message>
    <message id="182" name="SMALL_MAG">
      <description>Magnetometer sample, body frame.</description>
      <field type="float" name="xmag">Field along x.</field>
      <field type="float" name="ymag">Field along y.</field>
      <field type="float" name="zmag">Field along z.</field>
    </message>
    <message id="183" name="SMALL_BARO">
      <description>Barometer: altitude from pressure, pressure and temperature.</description>
      <field type="float" name="altitude" units="m">Pressure altitude.</field>
      <field type="float" name="pressure" units="Pa">Static pressure.</field>
      <field type="float" name="temperature" units="K">Sensor temperature.</field>
    </message>
    <message id="184" name="DIFF_PRESSURE">
      <description>Pitot (differential pressure) sample.</description>
      <field type="float" name="velocity" units="m/s">Airspeed from the pressure.</field>
      <field type="float" name="diff_pressure" units="Pa">Differential pressure.</field>
      <field type="float" name="temperature" units="K">Sensor temperature.</field>
    </message>
    <message id="187" name="SMALL_RANGE">
      <description>Downward range sensor; the firmware reports its own limits (sonar 0.25-8 m).</description>
      <field type="uint8_t" name="type" enum="ROSFLIGHT_RANGE_TYPE">Sensor kind.</field>
      <field type="float" name="range" units="m">Measured range.</field>
      <field type="float" name="max_range" units="m">Largest valid range.</field>
      <field type="float" name="min_range" units="m">Smallest valid range.</field>
    </message>
    <message id="188" name="ROSFLIGHT_CMD">
      <description>Command to the board (calibrations, parameters, reboot, version).</description>
      <field type="uint8_t" name="command" enum="ROSFLIGHT_CMD">The command.</field>
    </message>
    <message id="189" name="ROSFLIGHT_CMD_ACK">
      <description>Answer to a ROSFLIGHT_CMD.</description>
      <field type="uint8_t" name="command" enum="ROSFLIGHT_CMD">The command answered.</field>
      <field type="uint8_t" name="success" enum="ROSFLIGHT_CMD_RESPONSE">Whether it succeeded.</field>
    </message>
    <message id="190" name="ROSFLIGHT_OUTPUT_RAW">
      <description>The mixer's output channels.</description>
      <field type="uint64_t" name="stamp" units="us">Time since boot.</field>
      <field type="float[14]" name="values">Output per channel.</field>
    </message>
    <message id="191" name="ROSFLIGHT_STATUS">
      <description>Board state: arming, failsafe, who has control, errors.</description>
      <field type="uint8_t" name="armed">1 when armed.</field>
      <field type="uint8_t" name="failsafe">1 in failsafe (RC lost).</field>
      <field type="uint16_t" name="rc_override">Bits of the channels RC overrides (0 = offboard has every channel).</field>
      <field type="uint8_t" name="offboard">1 when a fresh offboard command is being flown.</field>
      <field type="uint8_t" name="error_code" enum="ROSFLIGHT_ERROR_CODE">Error bits.</field>
      <field type="uint8_t" name="control_mode" enum="OFFBOARD_CONTROL_MODE">Mode of the command being flown.</field>
      <field type="int16_t" name="num_errors">Count of errors since boot.</field>
      <field type="int16_t" name="loop_time_us" units="us">Duration of the last control loop.</field>
    </message>
    <message id="192" name="ROSFLIGHT_VERSION">
      <description>Firmware version string (the answer to SEND_VERSION).</description>
      <field type="char[50]" name="version">Version text.</field>
    </message>
    <message id="193" name="ROSFLIGHT_AUX_CMD">
      <description>Direct commands for auxiliary outputs.</description>
      <field type="uint8_t[14]" name="type_array" enum="ROSFLIGHT_AUX_CMD_TYPE">What each channel drives.</field>
      <field type="float[14]" name="aux_cmd_array">Command per channel.</field>
    </message>
    <message id="195" name="EXTERNAL_ATTITUDE">
      <description>An attitude measured outside the board (e.g. motion capture).</description>
      <field type="float" name="qw">Quaternion w.</field>
      <field type="float" name="qx">Quaternion x.</field>
      <field type="float" name="qy">Quaternion y.</field>
      <field type="float" name="qz">Quaternion z.</field>
    </message>
    <message id="196" name="ROSFLIGHT_HARD_ERROR">
      <description>The board recovered from a hard fault.</description>
      <field type="uint32_t" name="error_code">Fault code.</field>
      <field type="uint32_t" name="pc">Program counter at the fault.</field>
      <field type="uint32_t" name="reset_count">Resets so far.</field>
      <field type="uint32_t" name="doRearm">Whether the board re-armed itself.</field>
    </message>
    <message id="197" name="ROSFLIGHT_GNSS">
      <description>GNSS solution.</description>
      <field type="int64_t" name="seconds" units="s">Unix time.</field>
      <field type="int32_t" name="nanos" units="ns">Fraction of the Unix time.</field>
      <field type="uint8_t" name="fix_type" enum="GNSS_FIX_TYPE">Fix quality.</field>
      <field type="uint8_t" name="num_sat">Satellites used.</field>
      <field type="double" name="lat" units="deg">Latitude.</field>
      <field type="double" name="lon" units="deg">Longitude.</field>
      <field type="float" name="height" units="m">Height above mean sea level.</field>
      <field type="float" name="vel_n" units="m/s">North velocity.</field>
      <field type="float" name="vel_e" units="m/s">East velocity.</field>
      <field type="float" name="vel_d" units="m/s">Down velocity.</field>
      <field type="float" name="h_acc" units="m">Horizontal accuracy.</field>
      <field type="float" name="v_acc" units="m">Vertical accuracy.</field>
      <field type="float" name="s_acc" units="m/s">Speed accuracy.</field>
      <field type="uint64_t" name="rosflight_timestamp" units="us">Board time of validity.</field>
    </message>
    <message id="199" name="ROSFLIGHT_BATTERY_STATUS">
      <description>Battery monitor.</description>
      <field type="float" name="battery_voltage" units="V">Voltage.</field>
      <field type="float" name="battery_current" units="A">Current.</field>
    </message>
    <message id="253" name="STATUSTEXT">
      <description>Human-readable status from the board (arming refusals among them).</description>
      <field type="uint8_t" name="severity" enum="MAV_SEVERITY">MAV_SEVERITY of the text.</field>
      <field type="char[50]" name="text">Text, not necessarily NUL-terminated.</field>
    </message>
  </messages>
</mavlink>
