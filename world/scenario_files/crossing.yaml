# A car on the side road runs its stop line and drives into the side of the ego at the junction -> side.
# Its front reaches the ego's right side as the ego's centre reaches its path, if the ego kept its initial
# speed (a T-bone); it looks at nothing.
version: 1
name: crossing
description: a car on the side road runs its stop line into the ego's side
duration_s: 15
ego:
  column: E2
  start_s_m: 200
  speed_mps: main_road_speed_limit_mps
agents:
  - kind: vehicle
    variables:
      speed_factor: {uniform: [0.8, 1.1]}
      length: {uniform: [4.2, 5.0]}
      jitter_s: {uniform: [-0.08, 0.08]}
    column: N
    speed_mps: speed_factor * side_road_speed_limit_mps
    driver:
      attention_ttc_s: 0
    length_m: length
    meet_ego:
      time_offset_s: jitter_s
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
