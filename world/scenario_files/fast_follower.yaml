# The ego pulls away slowly; a speeding driver behind, eyes on the phone, looks up late -> rear.
# The follower notices the ego only when its time to collision falls to 1.2-1.6 s, and brakes (at up to
# 6 m/s^2) after a reaction time that leaves 0.55-0.7 s of it: braking from a closing speed c takes c / 12 s,
# so the 8.7-12.8 m/s at which it closes on an ego that keeps its initial 6-8 m/s end in a collision, and the
# at most 4.9 m/s on an ego at the speed limit do not.
version: 1
name: fast_follower
description: a speeding, distracted driver behind an ego that pulls away slowly
duration_s: 15
variables:
  ego_speed: {uniform: [6.0, 8.0]}
  follower_speed_factor: {uniform: [1.2, 1.35]}
  follower_speed: follower_speed_factor * main_road_speed_limit_mps
  attention: {uniform: [1.2, 1.6]}
  arrival_s: {uniform: [6.0, 9.0]}  # when it would reach an ego that kept its initial speed
ego:
  column: E2
  start_s_m: 150
  speed_mps: ego_speed
agents:
  - kind: vehicle
    variables:
      braking_left_s: {uniform: [0.55, 0.7]}
    column: E2
    start_s_m: ego_start_s_m - ego_length_m - (follower_speed - ego_speed_mps) * arrival_s
    speed_mps: follower_speed
    driver:
      attention_ttc_s: attention
      reaction_time_s: attention - braking_left_s
      max_decel_mps2: 6
  - kind: stream
    column: E1
    from_s_m: ego_start_s_m - 80
    to_s_m: ego_start_s_m + 150
    gap_m: [40, 80]
    speed_mps: {uniform: [0.9 * main_road_speed_limit_mps, main_road_speed_limit_mps]}
  - &oncoming
    kind: stream
    column: W1
    from_s_m: 150
    to_s_m: 600
    gap_m: [35, 80]
    speed_mps: {uniform: [0.75 * main_road_speed_limit_mps, main_road_speed_limit_mps]}
  - <<: *oncoming
    column: W2
environment:
  wind_speed_mps: {uniform: [0, 6]}
  wind_direction_rad: {uniform: [-pi, pi]}
  road_grade_rad: {uniform: [-0.04, 0.04]}
