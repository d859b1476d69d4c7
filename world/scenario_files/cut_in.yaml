# A faster car in the next lane pulls into the ego's lane right beside it, without looking -> side.
version: 1
name: cut_in
description: a faster car in the next lane cuts in beside the ego
duration_s: 15
variables:
  speed_factor: {uniform: [0.8, 0.95]}
  ego_speed: speed_factor * main_road_speed_limit_mps
  closing: {uniform: [0.5, 1.5]}
  trigger_ahead: {uniform: [-0.5, 1.5]}
  trigger_time: {uniform: [2.5, 5.0]}
ego:
  column: E2
  start_s_m: 150
  speed_mps: ego_speed
agents:
  - kind: vehicle
    column: E1
    # it is trigger_ahead metres ahead of an ego that kept its speed trigger_time seconds in
    start_s_m: ego_start_s_m + trigger_ahead - closing * trigger_time
    speed_mps: ego_speed + closing
    lane_change:
      offset_m: -lane_width_m
      duration_s: {uniform: [2.5, 3.5]}
      trigger_ahead_m: trigger_ahead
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
