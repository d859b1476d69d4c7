# The car ahead brakes hard to a stop (something ran onto the road), waits, drives on -> front.
version: 1
name: lead_brake
description: the car ahead brakes hard to a stop, waits, drives on
duration_s: 15
variables:
  speed_factor: {uniform: [0.8, 1.0]}
  ego_speed: speed_factor * main_road_speed_limit_mps
  headway_s: {uniform: [1.0, 1.6]}
  gap: ego_speed * headway_s  # bumper to bumper
ego:
  column: E2
  start_s_m: 150
  speed_mps: ego_speed
agents:
  - kind: vehicle
    column: E2
    start_s_m: ego_start_s_m + ego_length_m + gap
    speed_mps: ego_speed
    hard_brake:
      at_s: {uniform: [3.0, 6.0]}
      decel_mps2: {uniform: [6.0, 8.0]}
      hold_s: {uniform: [2.0, 4.0]}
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
