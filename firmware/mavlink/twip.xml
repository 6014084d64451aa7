<?xml version="1.0"?>
<!--
  twip dialect: MAVLink 2 messages of the two-wheeled inverted pendulum firmware.

  Everything standard comes from common.xml (HEARTBEAT, COMMAND_LONG/ACK, the
  parameter protocol, MANUAL_CONTROL, ATTITUDE, LOCAL_POSITION_NED,
  SYS_STATUS, STATUSTEXT). This file adds only what no common message covers:
  the trajectory-tracking state of the dual-loop controller, and the enums of
  our custom_mode numbers and command-refusal reasons.

  Message id 59900: all.xml (pymavlink 2.4.50) assigns common 0-10000,
  ASLUAV 8000-8999, uAvionix 10001-10999, loweheiser 10150-10199,
  ardupilotmega 11000-11999, icarous 42000-42999, Herelink/cubepilot
  50000-50099, csAirLink 52000-52099 and storm32/AVSSUAS 60000-60099; the
  next block to be handed out starts at 52100 and grows upwards. 59900 sits
  at the top of the unallocated 52100-59999 gap, the last part of it to be
  assigned, and clashes with no dialect in all.xml today (checked by
  tests/firmware/test_link.py against pymavlink's all dialect).

  The C headers and the Python module (pytwip.mavlink_dialect) are generated
  from this file at build time by pymavlink's mavgen; nothing generated is
  committed. See docs/link.md.
-->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>0</dialect>
  <enums>
    <enum name="TWIP_CUSTOM_MODE">
      <description>Operating mode of the twip firmware, carried in HEARTBEAT.custom_mode and set with MAV_CMD_DO_SET_MODE (param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = one of these).</description>
      <entry value="0" name="TWIP_CUSTOM_MODE_IDLE">
        <description>Torques zero; sensing and estimation run.</description>
      </entry>
      <entry value="1" name="TWIP_CUSTOM_MODE_BALANCE">
        <description>Balance in place (v_d = omega_d = 0). Needs armed.</description>
      </entry>
      <entry value="2" name="TWIP_CUSTOM_MODE_TRACK">
        <description>Follow the configured trajectory; its clock starts on entry. Needs armed.</description>
      </entry>
      <entry value="3" name="TWIP_CUSTOM_MODE_MANUAL">
        <description>Inner loop driven by MANUAL_CONTROL (x: forward speed, r: yaw rate). Needs armed.</description>
      </entry>
    </enum>
    <enum name="TWIP_CMD_REASON">
      <description>Why a command was refused: COMMAND_ACK.result_param2 when result is MAV_RESULT_DENIED or MAV_RESULT_TEMPORARILY_REJECTED.</description>
      <entry value="0" name="TWIP_CMD_REASON_NONE">
        <description>No reason (accepted, or unsupported).</description>
      </entry>
      <entry value="1" name="TWIP_CMD_REASON_ATTITUDE_NOT_READY">
        <description>Arming refused: the attitude filter is not initialised yet.</description>
      </entry>
      <entry value="2" name="TWIP_CMD_REASON_TILT_TOO_LARGE">
        <description>Arming refused: |theta| exceeds SAFE_ARM_TILT.</description>
      </entry>
      <entry value="3" name="TWIP_CMD_REASON_IMU_FAILING">
        <description>Arming refused: the IMU read is failing.</description>
      </entry>
      <entry value="4" name="TWIP_CMD_REASON_NOT_ARMED">
        <description>The requested mode needs the vehicle armed.</description>
      </entry>
      <entry value="5" name="TWIP_CMD_REASON_GCS_LINK_LOST">
        <description>Refused while the ground-station heartbeat is lost (failsafe); send heartbeats first.</description>
      </entry>
      <entry value="6" name="TWIP_CMD_REASON_BAD_PARAM">
        <description>A command parameter is invalid (unknown mode, base mode without MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, non-integral or NaN value, unknown message id).</description>
      </entry>
      <entry value="7" name="TWIP_CMD_REASON_INTERNAL">
        <description>The firmware refused for another internal reason (e.g. the controller could not be reset).</description>
      </entry>
      <entry value="8" name="TWIP_CMD_REASON_NO_POSITION">
        <description>TRACK needs a position: no UWB fix has initialised the estimator yet.</description>
      </entry>
      <entry value="9" name="TWIP_CMD_REASON_IMU_NOT_BOOTED">
        <description>Arming refused (TEMPORARILY_REJECTED): the MPU-6050 start-up has not run (IMU_BOOT_REQ = 1), or an IMU_* register parameter changed since; boot the IMU.</description>
      </entry>
      <entry value="10" name="TWIP_CMD_REASON_IMU_BOOT_FAILED">
        <description>Arming refused (DENIED): the MPU-6050 start-up failed (no device / dead bus, wrong WHO_AM_I, reset or register verify failure).</description>
      </entry>
      <entry value="11" name="TWIP_CMD_REASON_NOT_CALIBRATED">
        <description>Arming refused (TEMPORARILY_REJECTED): the gyro calibration is still running; hold the vehicle still for CAL_TIME_S.</description>
      </entry>
      <entry value="12" name="TWIP_CMD_REASON_CAL_FAILED">
        <description>Arming refused (DENIED): the calibrated gyro bias exceeded CAL_MAX_BIAS; boot the IMU again.</description>
      </entry>
      <entry value="13" name="TWIP_CMD_REASON_BATTERY_LOW">
        <description>Arming refused (TEMPORARILY_REJECTED): the filtered battery voltage is below BATT_LOW_VOLT or its failsafe is active; also TRACK/MANUAL while a battery failsafe holds or brakes the vehicle.</description>
      </entry>
      <entry value="14" name="TWIP_CMD_REASON_BATTERY_CRITICAL">
        <description>As BATTERY_LOW for BATT_CRT_VOLT (the critical stage).</description>
      </entry>
      <entry value="15" name="TWIP_CMD_REASON_MOTOR_OVERCURRENT">
        <description>Motion modes refused while braking to a disarm after a motor overcurrent (SAFE_OC_A for SAFE_OC_TIME).</description>
      </entry>
      <entry value="16" name="TWIP_CMD_REASON_UWB_NOT_CALIBRATED">
        <description>Arming refused (TEMPORARILY_REJECTED): the UWB range-offset calibration at the stand (UWB_CAL_EN = 1) has fewer than UWB_CAL_N ranges of some anchor; keep the vehicle disarmed and still at the stand until it has them (UWB_CAL_N = 0: no minimum).</description>
      </entry>
      <entry value="17" name="TWIP_CMD_REASON_TICK_FAULT">
        <description>Arming and the motion modes refused: the board's tick counter stalled (beyond SAFE_TICK_STALL), jumped (beyond SAFE_TICK_GAP) or went back, and has not yet advanced by one per step for 1 s (docs/firmware.md, "Time: the tick policy").</description>
      </entry>
    </enum>
    <enum name="TWIP_FAILSAFE">
      <description>Ground-station heartbeat failsafe stage (TWIP_TRACKING.failsafe).</description>
      <entry value="0" name="TWIP_FAILSAFE_NONE">
        <description>No failsafe.</description>
      </entry>
      <entry value="1" name="TWIP_FAILSAFE_HOLD">
        <description>Heartbeat lost for FS_GCS_HOLD_S: TRACK/MANUAL were switched to BALANCE (stop in place).</description>
      </entry>
      <entry value="2" name="TWIP_FAILSAFE_STOP">
        <description>Heartbeat lost for FS_GCS_STOP_S: controlled stop latched (balancing at standstill, motion modes refused) until a command after heartbeats return.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="59900" name="TWIP_TRACKING">
      <description>Trajectory-tracking state of the twip dual-loop controller, once per telemetry period (TEL_TRK_HZ). Frame: X forward, Y left, Z up; heading from X toward Y.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Controller time (tick x period) of this sample.</field>
      <field type="float" name="traj_t" units="s">Trajectory time (0 outside TRACK).</field>
      <field type="float" name="e_x" units="m">Kanayama error along the heading (0 outside TRACK).</field>
      <field type="float" name="e_y" units="m">Kanayama error across the heading (0 outside TRACK).</field>
      <field type="float" name="e_delta" units="rad">Heading error (0 outside TRACK).</field>
      <field type="float" name="s1" units="rad/s">Sliding variable s1 (yaw channel).</field>
      <field type="float" name="s2" units="rad/s">Sliding variable s2 (speed-tilt channel).</field>
      <field type="float" name="tau_l" units="N.m">Left wheel torque command.</field>
      <field type="float" name="tau_r" units="N.m">Right wheel torque command.</field>
      <field type="float" name="v_d" units="m/s">Desired forward speed (outer loop or joystick).</field>
      <field type="float" name="w_d" units="rad/s">Desired yaw rate (outer loop or joystick).</field>
      <field type="uint32_t" name="flags">Firmware flags (twip_flag_t bits of twip.h).</field>
      <field type="uint8_t" name="mode" enum="TWIP_CUSTOM_MODE">Operating mode.</field>
      <field type="uint8_t" name="ctrl_inner">Inner loop: 0 P, 1 S, 2 2S (CTRL_INNER).</field>
      <field type="uint8_t" name="ctrl_outer">Outer loop: 0 D, 1 B (CTRL_OUTER).</field>
      <field type="uint8_t" name="traj_type">Trajectory: 0 circle, 1 trifolium, 2 hexagon (TRAJ_TYPE).</field>
      <field type="uint8_t" name="failsafe" enum="TWIP_FAILSAFE">Ground-station failsafe stage.</field>
    </message>
  </messages>
</mavlink>
