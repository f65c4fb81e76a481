# Dress the rig's right arm with a sleeve held open by the left clamp.
# The clamp holds a 120-degree arc of the armhole rim (declared at scene build time);
# the right hand moves above and outside the opening, aligns with the interior target
# ring 9 cm inside the sleeve, stretches down the sleeve anchored on the clamp, then the
# clamp drags the armhole up the arm to the shoulder and lets go.
name: sleeve
description: Right arm into a sleeve held by the left clamp (reference rig).
scene: sleeve
garment: {kind: sleeve, radius: 0.06, length: 0.45, n_vertices: 528, interior_depth: 0.09}
grips:
  - {effector: l_clamp, feature: armhole, arc_deg: 140}
# The rim is held in the pad's face plane below a downward-pointing clamp, its opening
# facing the right arm; the left forearm stays clear of the space above it.
hold: {arc_in_pad_plane: true}
cloth_source: sim
# With `cloth_source: camera`: a physics prior (a 204-vertex flex of the sleeve moved by
# the joint state) predicts how the sleeve slides up the arm and rides on it, a motion
# depth cannot see; each fit pulls the prior 30 % of the way back. And the sleeve carries
# coloured dots (one every 4 cm, 3.6 cm across, six colours; `robodress dots sleeve` says
# where): each dot the colour image shows pins its vertex's place along the cloth.
# Held-out seeds 100-119, error on the seen vertices / all vertices: 1.34 / 2.15 cm with
# the dots, 2.58 / 3.17 cm with depth and the prior alone; camera dressing 59/60 on seeds
# 0-19, 100-119, 200-219 (benchmarks/README.md). For a garment without dots, set
# `markers: null`.
camera:
  prior_vertices: 204
  prior_gain: 0.3
  markers: {spacing: 0.04, radius: 0.018}
start_pose: start
poses:
  start:
    {l_shoulder_pitch: 1.527, l_shoulder_roll: -0.6, l_shoulder_yaw: 0.1, l_elbow: 0.0,
     l_wrist_pitch: -1.59, l_wrist_roll: -0.973, l_clamp: 0.0,
     r_shoulder_pitch: 0.0, r_shoulder_roll: 0.2, r_shoulder_yaw: 0.0, r_elbow: 0.3,
     r_wrist_pitch: 0.0, r_wrist_roll: 0.0}
  # Seed of the approach: hand above and outside the opening, pointing inward into it.
  pre_align:
    {r_shoulder_pitch: 1.268, r_shoulder_roll: 0.843, r_shoulder_yaw: -1.5, r_elbow: 1.429,
     r_wrist_pitch: 0.154, r_wrist_roll: 0.0}
  raise: {r_shoulder_pitch: 1.35}
  # The dressed arm reached forward and down, elbow open: the clamp can drag the rim past
  # an open elbow and up to the shoulder from above. Alignment can leave the arm bent
  # across the chest (the hand chases the opening), and a drag along a bent arm catches
  # the rim at the elbow (measured on seed 5: whole-arm 0.39 without this move, 0.90 with).
  dress: {r_shoulder_pitch: 0.89, r_shoulder_roll: 0.23, r_shoulder_yaw: -1.5, r_elbow: 0.68,
          r_wrist_pitch: 0.47}
actions:
  - {type: approach, effector: r_hand, feature: armhole, target: armhole_target, distance: 0.11,
     seed_pose: pre_align}
  # Head for the mean of the near-tie points (within 1 cm of geodesic distance) rather
  # than the single nearest: once the target ring is in view every ring pixel is nearest
  # by a hair and the hand chased a different edge of the ring each tick (measured over
  # seeds 0-19, 100-119, 200-219: 59/60 dressed with the mean, 57/60 without).
  - {type: align, effector: r_hand, feature: armhole, target: armhole_target, step: 0.007,
     timeout: 8.0, tie_tolerance: 0.01}
  - {type: stretch, effector: r_hand, anchor: l_clamp, distance: 0.08}
  # The seed's tracking action: back to the dressing style after the feedback phases.
  - {type: track, poses: [dress], optional: true}
  - {type: drag, effector: l_clamp, along: [r_wrist_pitch, r_elbow, r_shoulder_pitch],
     offset_from: armhole, stop_short: 0.02}
  # Raise the dressed arm toward horizontal before letting go, so the sleeve does not
  # slide back down a steep arm (measured: at 1000 vertices a 45-degree arm let the
  # armhole slide 12 cm in the second after the release).
  - {type: track, poses: [raise], optional: true}
  - {type: release, effector: l_clamp}
  - {type: idle, seconds: 1.0}
success:
  feature: armhole
  limb: [r_wrist_pitch, r_elbow, r_shoulder_pitch]
  min_whole_arm_ratio: 0.8
