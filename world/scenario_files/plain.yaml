# Ordinary traffic: slower cars ahead in the ego's lane, faster ones in the next lane, an attentive follower,
# oncoming traffic; through the intersection and into the curve.
version: 1
name: plain
description: ordinary traffic in both directions, an attentive follower
duration_s: 20
variables:
  speed_factor: {uniform: [0.8, 0.95]}
  ego_speed: speed_factor * main_road_speed_limit_mps
ego:
  column: E2
  start_s_m: 150
  speed_mps: ego_speed
agents:
  - kind: stream  # slower cars ahead in the ego's lane
    column: E2
    from_s_m: ego_start_s_m + 30
    to_s_m: ego_start_s_m + 200
    gap_m: [40, 90]
    speed_mps: {uniform: [0.6 * main_road_speed_limit_mps, 0.85 * main_road_speed_limit_mps]}
  - kind: stream  # faster cars in the next lane
    column: E1
    from_s_m: ego_start_s_m - 60
    to_s_m: ego_start_s_m + 200
    gap_m: [30, 70]
    speed_mps: {uniform: [0.85 * main_road_speed_limit_mps, 1.05 * main_road_speed_limit_mps]}
  - kind: vehicle  # an attentive follower
    variables:
      gap: {uniform: [25, 40]}
    column: E2
    start_s_m: ego_start_s_m - gap
    speed_mps: ego_speed_mps
    driver:
      desired_speed_mps: main_road_speed_limit_mps
  - &oncoming
    kind: stream  # westbound traffic, never in the ego's way
    column: W1
    from_s_m: 150
    to_s_m: 600
    gap_m: [35, 80]
    speed_mps: {uniform: [0.75 * main_road_speed_limit_mps, main_road_speed_limit_mps]}
  - <<: *oncoming
    column: W2
environment:  # a breeze from any direction and a gentle grade
  wind_speed_mps: {uniform: [0, 6]}
  wind_direction_rad: {uniform: [-pi, pi]}
  road_grade_rad: {uniform: [-0.04, 0.04]}
