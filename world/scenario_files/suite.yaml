# The built-in suite, in the order `--scenario all` cycles it (episode i: scenarios[i mod 5], seed SEED + i).
version: 1
scenarios:
  - file: plain.yaml
  - file: lead_brake.yaml
  - file: cut_in.yaml
  - file: crossing.yaml
  - file: fast_follower.yaml
