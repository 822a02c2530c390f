# ROS parameters of the hvsa nodes for the antagonistic joint of paper 000 (one file per robot).
# Every node takes `scenario` (a shipped scenario name or a file); the scenario gives plant,
# law, gains and controller model, and parameters given here or with -p override it.
#
#   hvsa_sim --ros-args -r __ns:=/hvsa --params-file config/antagonistic_joint.yaml
#   ros2 run hvsa hvsa_controller --ros-args -r __ns:=/hvsa \
#       --params-file $(ros2 pkg prefix hvsa)/share/hvsa/config/antagonistic_joint.yaml
/**/hvsa_sim:
  ros__parameters:
    scenario: antagonistic_ii
    mode: lockstep                 # or realtime
    lockstep_timeout: 5.0          # wall s a step may wait for its command
    command_timeout: 0.005         # simulated s (at most 0.01); realtime: older commands are stale
    stale_command_policy: brake    # realtime: brake (hold the motors) or zero motor torque
    reflex_max_consecutive: 100    # realtime: more stale periods in a row trip the reflex
    reflex_window: 1000            # realtime: periods of the stale-share test
    reflex_max_share: 0.5          # realtime: a larger stale share in the window trips it
    min_subscribers: 1             # lockstep: state readers needed before t = 0
/**/hvsa_controller:
  ros__parameters:
    scenario: antagonistic_ii
    torque_limit: 0.0              # N m, 0: the bound derived from the model (limits.py)
    max_gain_change_jump: 1.0      # N m; larger jumps of a runtime gain change are refused
    # Gains override the scenario's, e.g. (row-major matrices, diagonals or scalars):
    # gains.kz1: [10000.0, 0.0, 0.0, 10000.0]
/**/hvsa_recorder:
  ros__parameters:
    storage: mcap                  # or sqlite3
