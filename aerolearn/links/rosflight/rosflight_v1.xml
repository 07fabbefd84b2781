<?xml version="1.0"?>
<!--
  ROSflight 1.x firmware MAVLink dialect (MAVLink 1.0 wire format), the subset aerolearn uses.
  The 2.x dialect (the default) is rosflight.xml.

  Written for aerolearn from the published ROSflight 1.x message definitions: message ids,
  names, field names and field types are the firmware's (they fix the CRC_EXTRA bytes, so
  they must not change); the descriptions are ours. The common messages the firmware sends
  (HEARTBEAT, ATTITUDE_QUATERNION, STATUSTEXT, TIMESYNC) are repeated here because the
  dialect is generated stand-alone, without common.xml.

  Generated to Python by aerolearn/links/rosflight/dialect.py (mavgen, wire protocol 1.0).
-->
<mavlink>
  <version>3</version>
  <enums>
    <enum name="OFFBOARD_CONTROL_MODE">
      <description>How the four control channels of OFFBOARD_CONTROL are interpreted.</description>
      <entry value="0" name="MODE_PASS_THROUGH">
        <description>Channels go straight to the mixer (aileron, elevator, rudder, throttle).</description>
      </entry>
      <entry value="1" name="MODE_ROLLRATE_PITCHRATE_YAWRATE_THROTTLE">
        <description>Body rates in rad/s and throttle in [0, 1].</description>
      </entry>
      <entry value="2" name="MODE_ROLL_PITCH_YAWRATE_THROTTLE">
        <description>Roll and pitch angles in rad, yaw rate in rad/s, throttle in [0, 1].</description>
      </entry>
      <entry value="3" name="MODE_ROLL_PITCH_YAWRATE_ALTITUDE">
        <description>Roll, pitch, yaw rate and altitude above ground (not accepted by the firmware's offboard path).</description>
      </entry>
      <entry value="4" name="MODE_XVEL_YVEL_YAWRATE_ALTITUDE">
        <description>Body velocities, yaw rate and altitude (not accepted by the firmware's offboard path).</description>
      </entry>
      <entry value="5" name="MODE_XPOS_YPOS_YAW_ALTITUDE">
        <description>Position, yaw and altitude (not accepted by the firmware's offboard path).</description>
      </entry>
    </enum>
    <enum name="OFFBOARD_CONTROL_IGNORE">
      <description>Bits of OFFBOARD_CONTROL.ignore: a set bit means the channel is not used.</description>
      <entry value="0" name="IGNORE_NONE">
        <description>Use every channel.</description>
      </entry>
      <entry value="1" name="IGNORE_VALUE1">
        <description>Ignore x.</description>
      </entry>
      <entry value="2" name="IGNORE_VALUE2">
        <description>Ignore y.</description>
      </entry>
      <entry value="4" name="IGNORE_VALUE3">
        <description>Ignore z.</description>
      </entry>
      <entry value="8" name="IGNORE_VALUE4">
        <description>Ignore F.</description>
      </entry>
    </enum>
    <enum name="ROSFLIGHT_CMD">
      <description>Commands carried by ROSFLIGHT_CMD.</description>
      <entry value="0" name="ROSFLIGHT_CMD_RC_CALIBRATION"><description>Calibrate the RC trims.</description></entry>
      <entry value="1" name="ROSFLIGHT_CMD_ACCEL_CALIBRATION"><description>Calibrate the accelerometer.</description></entry>
      <entry value="2" name="ROSFLIGHT_CMD_GYRO_CALIBRATION"><description>Calibrate the gyro.</description></entry>
      <entry value="3" name="ROSFLIGHT_CMD_BARO_CALIBRATION"><description>Calibrate the barometer.</description></entry>
      <entry value="4" name="ROSFLIGHT_CMD_AIRSPEED_CALIBRATION"><description>Calibrate the airspeed sensor.</description></entry>
      <entry value="5" name="ROSFLIGHT_CMD_READ_PARAMS"><description>Read the parameters from flash.</description></entry>
      <entry value="6" name="ROSFLIGHT_CMD_WRITE_PARAMS"><description>Write the parameters to flash.</description></entry>
      <entry value="7" name="ROSFLIGHT_CMD_SET_PARAM_DEFAULTS"><description>Reset the parameters to their defaults.</description></entry>
      <entry value="8" name="ROSFLIGHT_CMD_REBOOT"><description>Reboot the board.</description></entry>
      <entry value="9" name="ROSFLIGHT_CMD_REBOOT_TO_BOOTLOADER"><description>Reboot into the bootloader.</description></entry>
      <entry value="10" name="ROSFLIGHT_CMD_SEND_VERSION"><description>Send ROSFLIGHT_VERSION.</description></entry>
    </enum>
    <enum name="ROSFLIGHT_CMD_RESPONSE">
      <description>Outcome reported by ROSFLIGHT_CMD_ACK.</description>
      <entry value="0" name="ROSFLIGHT_CMD_FAILED"><description>The command failed or is unknown.</description></entry>
      <entry value="1" name="ROSFLIGHT_CMD_SUCCESS"><description>The command was carried out.</description></entry>
    </enum>
    <enum name="ROSFLIGHT_ERROR_CODE">
      <description>Bits of ROSFLIGHT_STATUS.error_code.</description>
      <entry value="0" name="ROSFLIGHT_ERROR_NONE"><description>No error.</description></entry>
      <entry value="1" name="ROSFLIGHT_ERROR_INVALID_MIXER"><description>Mixer not valid.</description></entry>
      <entry value="2" name="ROSFLIGHT_ERROR_IMU_NOT_RESPONDING"><description>IMU silent.</description></entry>
      <entry value="4" name="ROSFLIGHT_ERROR_RC_LOST"><description>RC signal lost.</description></entry>
      <entry value="8" name="ROSFLIGHT_ERROR_UNHEALTHY_ESTIMATOR"><description>Attitude estimator unhealthy.</description></entry>
      <entry value="16" name="ROSFLIGHT_ERROR_TIME_GOING_BACKWARDS"><description>Clock went backwards.</description></entry>
      <entry value="32" name="ROSFLIGHT_ERROR_UNCALIBRATED_IMU"><description>IMU not calibrated.</description></entry>
    </enum>
    <enum name="ROSFLIGHT_RANGE_TYPE">
      <description>Kind of range sensor in SMALL_RANGE.</description>
      <entry value="0" name="ROSFLIGHT_RANGE_SONAR"><description>Ultrasonic sonar.</description></entry>
      <entry value="1" name="ROSFLIGHT_RANGE_LIDAR"><description>Laser range finder.</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="0" name="HEARTBEAT">
      <description>The board is alive; sent at 1 Hz (autopilot 0, component 250 on ROSflight).</description>
      <field type="uint8_t" name="type">MAV_TYPE of the vehicle.</field>
      <field type="uint8_t" name="autopilot">MAV_AUTOPILOT; ROSflight sends 0 (generic).</field>
      <field type="uint8_t" name="base_mode">MAV_MODE_FLAG bits (128 = armed).</field>
      <field type="uint32_t" name="custom_mode">Autopilot-specific mode (unused by ROSflight).</field>
      <field type="uint8_t" name="system_status">MAV_STATE of the system.</field>
      <field type="uint8_t_mavlink_version" name="mavlink_version">MAVLink version, filled in by the protocol.</field>
    </message>
    <message id="20" name="PARAM_REQUEST_READ">
      <description>Ask for one parameter by name (param_index -1) or by index.</description>
      <field type="uint8_t" name="target_system">Board system id.</field>
      <field type="uint8_t" name="target_component">Board component id.</field>
      <field type="char[16]" name="param_id">Parameter name, NUL-padded.</field>
      <field type="int16_t" name="param_index">Index, or -1 to use param_id.</field>
    </message>
    <message id="22" name="PARAM_VALUE">
      <description>One parameter's value (the answer to a read, a set, or a list).</description>
      <field type="char[16]" name="param_id">Parameter name, NUL-padded.</field>
      <field type="float" name="param_value">Value (an integer parameter is carried as its number, as a float).</field>
      <field type="uint8_t" name="param_type">Storage type.</field>
      <field type="uint16_t" name="param_count">How many parameters the board has.</field>
      <field type="uint16_t" name="param_index">Index of this one.</field>
    </message>
    <message id="23" name="PARAM_SET">
      <description>Set one parameter (the board answers with PARAM_VALUE; saved only by WRITE_PARAMS).</description>
      <field type="uint8_t" name="target_system">Board system id.</field>
      <field type="uint8_t" name="target_component">Board component id.</field>
      <field type="char[16]" name="param_id">Parameter name, NUL-padded.</field>
      <field type="float" name="param_value">New value.</field>
      <field type="uint8_t" name="param_type">Storage type.</field>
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
    <message id="111" name="TIMESYNC">
      <description>Time synchronisation between board and companion.</description>
      <field type="int64_t" name="tc1">Responder's time (0 in a request), ns.</field>
      <field type="int64_t" name="ts1">Requester's time, ns.</field>
    </message>
    <message id="180" name="OFFBOARD_CONTROL">
      <description>Offboard command from the companion; times out after 100 ms (OFFBOARD_TIMEOUT), then RC has control.</description>
      <field type="uint8_t" name="mode" enum="OFFBOARD_CONTROL_MODE">How x, y, z, F are interpreted.</field>
      <field type="uint8_t" name="ignore" enum="OFFBOARD_CONTROL_IGNORE">Channels to ignore (bit set = ignore).</field>
      <field type="float" name="x">Roll channel (angle, rate or aileron per mode).</field>
      <field type="float" name="y">Pitch channel (angle, rate or elevator per mode).</field>
      <field type="float" name="z">Yaw channel (rate or rudder per mode).</field>
      <field type="float" name="F">Throttle channel in [0, 1].</field>
    </message>
    <message id="181" name="SMALL_IMU">
      <description>Raw IMU sample: specific force and body rates, body FRD.</description>
      <field type="uint64_t" name="time_boot_us" units="us">Measurement time since boot.</field>
      <field type="float" name="xacc" units="m/s/s">Specific force along x.</field>
      <field type="float" name="yacc" units="m/s/s">Specific force along y.</field>
      <field type="float" name="zacc" units="m/s/s">Specific force along z.</field>
      <field type="float" name="xgyro" units="rad/s">Rate about x.</field>
      <field type="float" name="ygyro" units="rad/s">Rate about y.</field>
      <field type="float" name="zgyro" units="rad/s">Rate about z.</field>
      <field type="float" name="temperature" units="K">IMU temperature.</field>
    </message>
    <message id="183" name="SMALL_BARO">
      <description>Barometer: altitude from pressure, pressure and temperature.</description>
      <field type="float" name="altitude" units="m">Pressure altitude.</field>
      <field type="float" name="pressure" units="Pa">Static pressure.</field>
      <field type="float" name="temperature" units="K">Sensor temperature.</field>
    </message>
    <message id="187" name="SMALL_RANGE">
      <description>Downward range sensor (sonar or lidar).</description>
      <field type="uint8_t" name="type" enum="ROSFLIGHT_RANGE_TYPE">Sensor kind.</field>
      <field type="float" name="range" units="m">Measured range.</field>
      <field type="float" name="max_range" units="m">Largest valid range.</field>
      <field type="float" name="min_range" units="m">Smallest valid range.</field>
    </message>
    <message id="188" name="ROSFLIGHT_CMD">
      <description>Command to the board (calibrations, parameters, reboot).</description>
      <field type="uint8_t" name="command" enum="ROSFLIGHT_CMD">The command.</field>
    </message>
    <message id="189" name="ROSFLIGHT_CMD_ACK">
      <description>Answer to a ROSFLIGHT_CMD.</description>
      <field type="uint8_t" name="command" enum="ROSFLIGHT_CMD">The command answered.</field>
      <field type="uint8_t" name="success" enum="ROSFLIGHT_CMD_RESPONSE">Whether it succeeded.</field>
    </message>
    <message id="191" name="ROSFLIGHT_STATUS">
      <description>Board state: arming, failsafe, who has control, errors.</description>
      <field type="uint8_t" name="armed">1 when armed.</field>
      <field type="uint8_t" name="failsafe">1 in failsafe (RC lost).</field>
      <field type="uint8_t" name="rc_override">1 when RC has control (override switch or no fresh offboard command).</field>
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
    <message id="253" name="STATUSTEXT">
      <description>Human-readable status from the board.</description>
      <field type="uint8_t" name="severity">MAV_SEVERITY of the text.</field>
      <field type="char[50]" name="text">Text, not necessarily NUL-terminated.</field>
    </message>
  </messages>
</mavlink>
