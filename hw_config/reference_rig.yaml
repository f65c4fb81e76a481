# Hardware config of the reference rig (sim/reference_rig): which servo drives which MJCF joint.
# The MJCF stays the source of truth; limits here may only be tighter than its joint ranges.
# Use a stable port path (ls /dev/serial/by-id/) and set the FTDI latency timer to 1 ms:
#   echo 1 | sudo tee /sys/bus/usb-serial/devices/ttyUSB0/latency_timer
port: /dev/serial/by-id/usb-FTDI_USB__-__Serial_Converter_FT000000-if00-port0
baud: 1000000
latency_ms: null            # null: read the FTDI latency timer, else 1 ms
control_rate_hz: 50
operating_mode: extended_position   # the servos ignore their position limits: the host enforces them
return_delay_us: 2
fast_sync_read: auto        # used when every servo's firmware answers it
state_read: auto            # indirect addresses when every model has them
calibration: calibration/reference_rig.yaml
joints:
  - {joint: l_shoulder_pitch, id: 1, model: XM540-W270}
  - {joint: l_shoulder_roll, id: 2, model: XM540-W270}
  - {joint: l_shoulder_yaw, id: 3, model: XM430-W350}
  - {joint: l_elbow, id: 4, model: XM430-W350, direction: -1}
  - {joint: l_wrist_pitch, id: 5, model: XM430-W350}
  - {joint: l_wrist_roll, id: 6, model: XM430-W350, limits: [-2.5, 2.5]}
  - {joint: l_clamp, id: 7, model: XL430-W250}
  - {joint: r_shoulder_pitch, id: 11, model: XM540-W270, direction: -1}
  - {joint: r_shoulder_roll, id: 12, model: XM540-W270}
  - {joint: r_shoulder_yaw, id: 13, model: XM430-W350}
  - {joint: r_elbow, id: 14, model: XM430-W350}
  - {joint: r_wrist_pitch, id: 15, model: XM430-W350}
  - {joint: r_wrist_roll, id: 16, model: XM430-W350, limits: [-2.5, 2.5]}
gripper: {joint: l_clamp, effector: l_clamp, open: 0.5, closed: 0.02}
safety:
  watchdog_ms: 100          # the servos stop if the host falls silent this long
  max_failed_cycles: 3      # consecutive failed cycles before a safe stop
  read_retries: 2           # group reads retried within a tick; the rest of the tick goes to cheaper hardware-error checks
  temperature_warn_c: 65
  temperature_stop_c: 72
  voltage_min_v: 10.0
  voltage_max_v: 14.8
  voltage_warn_margin_v: 0.5
  stop: hold                # hold (torque on, goal = present) or torque_off
camera:
  kind: oak-d
  serial: null
  T_world_camera:           # 1.6 m in front of the torso at 1.2 m height, looking back at it
    - [0.0, 0.0, -1.0, 1.6]
    - [1.0, 0.0, 0.0, 0.0]
    - [0.0, -1.0, 0.0, 1.2]
    - [0.0, 0.0, 0.0, 1.0]
