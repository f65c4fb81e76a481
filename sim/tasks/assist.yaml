# Assisted dressing (the Assistive Gym setting): the rig's left clamp holds a sleeve by the
# top of its armhole around a static mannequin's wrist and drags it over the hand, the
# forearm and the upper arm to the shoulder. Success: no piercing and a whole-arm ratio of
# at least 0.67 (Assistive Gym's 0.4 m on a 0.6 m arm).
name: assist
description: The left clamp pulls a sleeve up a static mannequin arm.
scene: assist
garment: {kind: sleeve, radius: 0.06, length: 0.45, n_vertices: 528, interior_depth: 0.09}
grips:
  - {effector: l_clamp, feature: armhole, arc_deg: 120}
cloth_source: sim
start_pose: start
poses:
  start:
    {l_shoulder_pitch: 1.202, l_shoulder_roll: 0.697, l_shoulder_yaw: -0.866, l_elbow: 0.365,
     l_wrist_pitch: -1.169, l_wrist_roll: 1.458, l_clamp: 0.0,
     r_shoulder_pitch: 0.0, r_shoulder_roll: 0.2, r_shoulder_yaw: 0.0, r_elbow: 0.3,
     r_wrist_pitch: 0.0, r_wrist_roll: 0.0}
actions:
  - {type: idle, seconds: 0.3}
  - {type: drag, effector: l_clamp, along: [mannequin_wrist, mannequin_elbow, mannequin_shoulder],
     offset_from: armhole}
  - {type: release, effector: l_clamp}
  - {type: idle, seconds: 1.0}
success:
  feature: armhole
  limb: [mannequin_wrist, mannequin_elbow, mannequin_shoulder]
  min_whole_arm_ratio: 0.67
  require_crossing: false
