<?xml version="1.0"?>
<!-- squidctl's MAVLink 2 dialect for Model-4's servo board (docs/protocol.md).
     Standard messages come from common.xml (HEARTBEAT with MAV_TYPE_SUBMARINE, COMMAND_LONG
     MAV_CMD_COMPONENT_ARM_DISARM + COMMAND_ACK, SYS_STATUS, ATTITUDE, LOCAL_POSITION_NED,
     TIMESYNC).  The custom ids 42100-42199 are not used by any dialect in pymavlink's all.xml. -->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>0</dialect>
  <enums>
    <enum name="SQUID_FAILSAFE">
      <description>Why the board is holding the fins flat (BOARD_STATUS.failsafe).</description>
      <entry value="0" name="SQUID_FAILSAFE_NONE"><description>Commands are followed.</description></entry>
      <entry value="1" name="SQUID_FAILSAFE_DISARMED"><description>Disarmed: fins flat.</description></entry>
      <entry value="2" name="SQUID_FAILSAFE_COMMAND_TIMEOUT"><description>No valid fin command for 0.5 s: fins ramped flat.</description></entry>
      <entry value="3" name="SQUID_FAILSAFE_HEARTBEAT_TIMEOUT"><description>No heartbeat from the controller for 0.5 s: fins ramped flat.</description></entry>
      <entry value="4" name="SQUID_FAILSAFE_ALL_STOP"><description>All-stop received: fins flat until re-armed.</description></entry>
    </enum>
    <enum name="SQUID_FAULT" bitmask="true">
      <description>Board faults (BOARD_STATUS.faults).</description>
      <entry value="1" name="SQUID_FAULT_RATE_LIMITED"><description>A ray set-point moved faster than the servo rate limit and was slowed.</description></entry>
      <entry value="2" name="SQUID_FAULT_RANGE_CLIPPED"><description>A set-point beyond the servo range was clipped.</description></entry>
      <entry value="4" name="SQUID_FAULT_UNDERVOLTAGE"><description>Supply voltage below the servo minimum.</description></entry>
      <entry value="8" name="SQUID_FAULT_COMMAND_REJECTED"><description>The last fin command was outside the board's limits and was ignored.</description></entry>
      <entry value="16" name="SQUID_FAULT_LEAK"><description>The leak detector reads water now (its own report: NAMED_VALUE_INT "LEAK" = 1). Not set when the board has no detector or its reading is stale: that is "not known", not "dry".</description></entry>
      <entry value="32" name="SQUID_FAULT_SERVO_DRIVER"><description>The servo driver is not known to be healthy: an update (or a position read-back) failed since the last status, its last update failed, or -- a real driver -- no update has completed within the 0.5 s failsafe bound (a stalled servo loop, or none written yet). A board that cannot say its driver took the last update sets it. Simulated servos (the emulator, board serve --servos sim) are healthy unless the simulated board injects a servo fault.</description></entry>
    </enum>
    <enum name="SQUID_TRIM_VALID" bitmask="true">
      <description>Which TRIM fields are set-points (the rest are ignored).</description>
      <entry value="1" name="SQUID_TRIM_VALID_WEIGHT_X"><description>cg_weight_mm[0] is set.</description></entry>
      <entry value="2" name="SQUID_TRIM_VALID_WEIGHT_Z"><description>cg_weight_mm[1] is set.</description></entry>
      <entry value="4" name="SQUID_TRIM_VALID_PISTON_FORE"><description>piston_volume_ml[0] is set.</description></entry>
      <entry value="8" name="SQUID_TRIM_VALID_PISTON_AFT"><description>piston_volume_ml[1] is set.</description></entry>
      <entry value="16" name="SQUID_TRIM_VALID_BG"><description>bg_mm is set.</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="42100" name="SQUID_FIN_WAVE">
      <description>The travelling wave of both side fins (Eqs. 3.1, 3.2, 4.20). Sent by the controller at 20 Hz; each valid one feeds the board's 0.5 s command watchdog.</description>
      <field type="uint8_t" name="target_system">System ID</field>
      <field type="uint8_t" name="target_component">Component ID</field>
      <field type="float" name="right_freq" units="Hz">Right fin wave frequency N, signed: &gt; 0 pushes forward, &lt; 0 reverses the wave, 0 is flat.</field>
      <field type="float" name="right_amplitude" units="deg">Right fin ray amplitude theta_max, 0 &lt;= value &lt; 90.</field>
      <field type="float" name="right_center" units="deg">Right fin centre of oscillation theta_c.</field>
      <field type="float" name="right_wave_number">Right fin waves on the fin, K*fL (&gt; 0).</field>
      <field type="float" name="left_freq" units="Hz">Left fin wave frequency N, signed.</field>
      <field type="float" name="left_amplitude" units="deg">Left fin ray amplitude theta_max.</field>
      <field type="float" name="left_center" units="deg">Left fin centre of oscillation theta_c.</field>
      <field type="float" name="left_wave_number">Left fin K*fL.</field>
    </message>
    <message id="42101" name="SQUID_RAY_SETPOINTS">
      <description>Direct set-points of all 34 fin rays and both caudal servos in one frame (bypasses the wave generator until the next SQUID_FIN_WAVE).</description>
      <field type="uint8_t" name="target_system">System ID</field>
      <field type="uint8_t" name="target_component">Component ID</field>
      <field type="uint64_t" name="valid_mask" display="bitmask">Bit i set: angle[i] is a set-point; clear: hold that servo. Bits 36-63 must be 0.</field>
      <field type="int16_t[36]" name="angle" units="cdeg">Rays 0-16 right fin (root to tip), 17-33 left fin, 34-35 caudal servos.</field>
    </message>
    <message id="42102" name="SQUID_CAUDAL">
      <description>Caudal (tail) fin angles; the model uses their mean as Eq. 4.19's ang.</description>
      <field type="uint8_t" name="target_system">System ID</field>
      <field type="uint8_t" name="target_component">Component ID</field>
      <field type="float[2]" name="angle" units="deg">Caudal servo angles (upper, lower); &gt; 0 turns the vehicle left.</field>
    </message>
    <message id="42103" name="SQUID_TRIM">
      <description>Trim and ballast set-points: moving weights (centre of gravity) and buoyancy pistons.</description>
      <field type="uint8_t" name="target_system">System ID</field>
      <field type="uint8_t" name="target_component">Component ID</field>
      <field type="uint8_t" name="valid" enum="SQUID_TRIM_VALID" display="bitmask">Which fields are set-points.</field>
      <field type="float[2]" name="cg_weight" units="mm">Moving-weight positions: [0] fore-aft from its rail centre (+ forward), [1] vertical (+ up).</field>
      <field type="float[2]" name="piston_volume" units="mL">Ballast piston volumes: [0] fore, [1] aft (+ = water out, more buoyancy).</field>
      <field type="float" name="bg" units="mm">Vertical distance BG from the centre of gravity up to the centre of buoyancy (Table 2.1).</field>
    </message>
    <message id="42104" name="SQUID_ALL_STOP">
      <description>All stop: fins flat at once, board stays in SQUID_FAILSAFE_ALL_STOP until re-armed.</description>
      <field type="uint8_t" name="target_system">System ID</field>
      <field type="uint8_t" name="target_component">Component ID</field>
      <field type="uint8_t" name="reason">0 operator, 1 controller software, 2 watchdog.</field>
    </message>
    <message id="42105" name="SQUID_BOARD_STATUS">
      <description>Board status at 10 Hz.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Board clock.</field>
      <field type="uint8_t" name="armed">1 armed, 0 disarmed.</field>
      <field type="uint8_t" name="failsafe" enum="SQUID_FAILSAFE">Failsafe state.</field>
      <field type="float" name="right_freq" units="Hz">Applied right fin N (0 while in failsafe).</field>
      <field type="float" name="right_amplitude" units="deg">Applied right fin theta_max.</field>
      <field type="float" name="right_center" units="deg">Applied right fin theta_c.</field>
      <field type="float" name="right_wave_number">Applied right fin K*fL.</field>
      <field type="float" name="left_freq" units="Hz">Applied left fin N.</field>
      <field type="float" name="left_amplitude" units="deg">Applied left fin theta_max.</field>
      <field type="float" name="left_center" units="deg">Applied left fin theta_c.</field>
      <field type="float" name="left_wave_number">Applied left fin K*fL.</field>
      <field type="float" name="caudal" units="deg">Applied caudal angle (mean of both servos).</field>
      <field type="uint16_t" name="supply_voltage" units="mV">Servo supply voltage from the board's battery monitor (the voltage its BATTERY_STATUS reports) while its reading is fresh; UINT16_MAX unknown (no monitor, or its reading is stale). An emulator without a simulated battery reports its model's nominal supply.</field>
      <field type="uint32_t" name="faults" enum="SQUID_FAULT" display="bitmask">Faults seen since the last status.</field>
      <field type="uint32_t" name="last_command_age" units="ms">Age of the last valid fin command; UINT32_MAX never.</field>
      <field type="uint32_t" name="commands_received">Valid command frames received since boot.</field>
      <field type="uint32_t" name="commands_rejected">Frames rejected (bad CRC, bad signature, out of limits) since boot.</field>
      <field type="float" name="max_ray_angle" units="deg">Largest |ray angle - 0| of the 34 side-fin rays now (0 = fins flat).</field>
    </message>
    <message id="42106" name="SQUID_RAY_ANGLES">
      <description>The 34 ray and 2 caudal angles the board is driving now (after range and rate limits), at 10 Hz.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Board clock.</field>
      <field type="int16_t[36]" name="angle" units="cdeg">Same layout as SQUID_RAY_SETPOINTS.</field>
    </message>
    <message id="42107" name="SQUID_SIM_STEP">
      <description>Emulator only (the real board ignores it): hold the model clock and advance it by `steps` model steps now (0: just hold); the emulator answers with BOARD_STATUS, RAY_ANGLES, ATTITUDE, LOCAL_POSITION_NED and then echoes this message with steps = total steps since reboot. steps = UINT32_MAX gives the clock back to real time.</description>
      <field type="uint8_t" name="target_system">System ID</field>
      <field type="uint8_t" name="target_component">Component ID</field>
      <field type="uint32_t" name="steps">Model steps to advance (request) or steps since reboot (reply).</field>
      <field type="uint16_t" name="request_id">Echoed in the reply.</field>
    </message>
    <message id="42108" name="SQUID_BOARD_INFO">
      <description>What the board is: sent at 1 Hz and on MAV_CMD_REQUEST_MESSAGE (param1 = 42108). A controller running a lockstep schedule checks dt and the model fingerprint before trusting the numbers.</description>
      <field type="uint32_t" name="dt" units="us">Control (and emulator model) step.</field>
      <field type="uint32_t" name="model_crc">CRC-32 of the emulator's packed model parameters and fin chart (protocols.vehicle.model_fingerprint); 0 on a real board or without physics.</field>
      <field type="float" name="servo_range" units="deg">Largest ray angle a servo reaches.</field>
      <field type="float" name="servo_rate" units="deg/s">Largest ray angular speed.</field>
      <field type="float" name="caudal_range" units="deg">Largest caudal angle.</field>
      <field type="uint8_t" name="rays_per_fin">Servo-driven rays per side fin.</field>
      <field type="uint8_t" name="flags" display="bitmask">1: emulator (SQUID_SIM_STEP lockstep available), 2: physics model running, 4: depth sensor (SCALED_PRESSURE), 8: IMU (ATTITUDE), 16: DVL (ODOMETRY), 32: position fix (VISION_POSITION_ESTIMATE), 64: servo calibration loaded -- a calibration file gives every servo its channel, direction, neutral and stops; the board's built-in default map is not one.  Simulated servos (an emulator, board serve --servos sim) set it: they are the commanded angle by construction, with no mechanism a calibration could describe.  A board that does not set it is refused arming by ARMING_CHECK's system check ("PreArm: Servo calibration not loaded").</field>
    </message>
    <message id="42109" name="SQUID_BOARD_BUSY">
      <description>Sent by a board (over TCP: the XPort or squidctl board serve/emulate) to a second controller that connects while it serves one; the board then closes that connection without reading a byte of it. A controller reports "board busy: another controller is connected".</description>
      <field type="uint32_t" name="served_ms" units="ms">How long the board has served its current controller.</field>
      <field type="uint8_t" name="reason">1: another controller is connected.</field>
    </message>
  </messages>
</mavlink>
