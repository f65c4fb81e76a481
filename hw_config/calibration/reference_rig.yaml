# Calibration of the reference rig, written by the calibration tool.
# q = direction * (ticks - 2048 - offset) * 2 pi / 4096; the offset is applied on the host
# (offset_applied: host) or written to the servo's Homing Offset register (servo), never both.
version: 1
rig: reference_rig
created: "2026-01-15T10:00:00Z"
joints:
  l_shoulder_pitch: {offset: 12, direction: 1, range: [-0.85, 2.85], offset_applied: host}
  l_shoulder_roll: {offset: -35, direction: 1, range: [-0.65, 1.65], offset_applied: host}
  l_shoulder_yaw: {offset: 4, direction: 1, range: [-1.55, 1.55], offset_applied: host}
  l_elbow: {offset: -20, direction: -1, range: [-0.05, 2.45], offset_applied: host}
  l_wrist_pitch: {offset: 8, direction: 1, range: [-1.65, 1.65], offset_applied: host}
  l_wrist_roll: {offset: 0, direction: 1, range: [-2.65, 2.65], offset_applied: host}
  l_clamp: {offset: 150, direction: 1, range: [-0.02, 0.62], offset_applied: servo}
  r_shoulder_pitch: {offset: -9, direction: -1, range: [-0.85, 2.85], offset_applied: host}
  r_shoulder_roll: {offset: 27, direction: 1, range: [-0.65, 1.65], offset_applied: host}
  r_shoulder_yaw: {offset: -3, direction: 1, range: [-1.55, 1.55], offset_applied: host}
  r_elbow: {offset: 16, direction: 1, range: [-0.05, 2.45], offset_applied: host}
  r_wrist_pitch: {offset: -6, direction: 1, range: [-1.65, 1.65], offset_applied: host}
  r_wrist_roll: {offset: 2, direction: 1, range: [-2.65, 2.65], offset_applied: host}
