# The default graph: the whole system, closed loop, against the built-in field simulator.
#   rowpilot launch graph.yaml                     # the simulator (no hardware)
#   rowpilot launch graph.yaml --profile vehicle   # on the rover: OAK-D camera, serial GNSS and steering
# The rover (seed 000's articulated cotton harvester) drives along the centre line between two cotton
# rows at 3 km/h; the monitor prints a status line every second and refreshes out/view.png.
namespace: rover/1
clock: driven                  # sim_steer publishes the simulated time on `clock`
bus:
  hub: tcp/127.0.0.1:7447      # the launcher listens here; nodes and tools connect here
  multicast_scouting: false    # fails silently in containers and on a rover without Wi-Fi
  shared_memory: true

# One field for every simulated driver. Its rows curve gently away from the straight AB line the
# fuser is given: the rows node keeps the rover on them.
x-field: &field {kind: cotton, seed: 0}

nodes:
  # -- simulated drivers: one world, the real serial protocols over ptys ----------------------
  - name: sim_steer
    run: rowpilot.drivers.sim_steer
    # real time, but never ahead of the camera: on a loaded machine the world waits (up to 1 s a
    # frame) for the camera's frame that is due, so the rows and the row end are seen in time
    params: {<<: *field, link: /tmp/rowpilot-sim/steer, lockstep_period_s: 0.2}
    inputs: {camera_truth: sim/truth}
    outputs: {clock: clock, pose: sim/pose}
  - name: sim_gnss
    run: rowpilot.drivers.sim_gnss
    params: {<<: *field, link: /tmp/rowpilot-sim/gnss, rate_hz: 10}
    inputs: {pose: sim/pose}
  - name: camera
    run: rowpilot.drivers.sim_camera
    params: {<<: *field, width: 640, height: 480, rate_hz: 5}
    inputs: {pose: sim/pose}
    outputs: {rgb: camera/rgb, depth: camera/depth, info: camera/info, truth: sim/truth}
    hang_timeout_s: 15         # it builds the field's first patch before its first frame
  - name: front_camera         # looking ahead from the cab roof, 30° down: the row end for the headland node
    run: rowpilot.drivers.sim_camera
    params: {<<: *field, rig: seed002-headland, width: 320, height: 240, rate_hz: 2, frame_id: front}
    inputs: {pose: sim/pose}
    outputs: {rgb: front/rgb, depth: front/depth, info: front/info}
    hang_timeout_s: 15

  # -- the real drivers, reading the simulator's ptys exactly as they read a receiver and a controller
  - name: gnss
    run: rowpilot.drivers.gnss
    params: {port: /tmp/rowpilot-sim/gnss}
    outputs: {fix: gnss/fix}
  - name: steer
    run: rowpilot.drivers.steer
    params: {port: /tmp/rowpilot-sim/steer}
    inputs: {cmd: steer/cmd}
    outputs: {status: steer/status}

  # -- perception ----------------------------------------------------------------------------
  - name: rows
    run: rowpilot.nodes.rows
    # seed 004's Pattern Hough on canopy heights, then the rows' weighted centre lines (lsq): the
    # cotton preset of `rowpilot eval rows` (nodes/rows/README.md: on this camera success 1.000,
    # 0.72 deg, 0.021 m; without lsq 0.933, 3.94 deg, 0.041 m; seed 000's depth windows: 0.633)
    params: {method: pattern, feature: depth, keep_depth: 0.5, min_height_m: 0.15, min_pattern_cells: 100,
             theta_range_deg: 20, depth_stride: 4, expected_spacing_m: 0.914, pattern_refine: lsq}
    inputs: {depth: camera/depth, rgb: camera/rgb, info: camera/info}
    outputs: [rows]
  - name: bolls
    run: rowpilot.nodes.bolls
    inputs: {rgb: camera/rgb, depth: camera/depth, info: camera/info}
    outputs: [bolls]
    hang_timeout_s: 5
  - name: edge
    run: rowpilot.nodes.edge
    inputs: {depth: camera/depth, info: camera/info}
    outputs: [edge]
  - name: headland             # the end of the rows ahead, and the turn into the next pass two rows over
    run: rowpilot.nodes.headland
    params: {row_spacing_m: 1.828, crop_feature: height}   # row ends from canopy height: plant gaps are no end
    inputs: {rgb: front/rgb, depth: front/depth, info: front/info, state: state}
    outputs: [headland]

  # -- guidance --------------------------------------------------------------------------------
  - name: fuser
    run: rowpilot.nodes.fuser
    # follow the rows the camera sees (they wander off the AB line); their noise is learned online
    # from the 2 cm / 0.02 rad floor (`rowpilot eval guidance --vision detector`: outage 1.00 cm
    # RMS; trusting them only 0.10 / 0.10: 2.39)
    params: {guidance: ab, ab_a_lat_deg: 31.4667, ab_a_lon_deg: -83.5167,
             ab_b_lat_deg: 31.4667, ab_b_lon_deg: -83.5145, row_spacing_m: 0.914, follow: rows}
    inputs: {fix: gnss/fix, rows: rows, cmd: steer/cmd}
    outputs: [state]
  - name: pilot
    run: rowpilot.nodes.pilot
    inputs: {state: state, headland: headland}   # at the row end it turns into the next pass
    outputs: {cmd: steer/cmd}

  # -- every session recorded: `rowpilot info out/session_000.mcap`, `rowpilot replay ...` -------
  - name: recorder
    run: rowpilot.recorder
    params: {output: out/session.mcap, keys: ["rover/1/**"], frames_exclusive: true,
             image_format: jpeg, split_s: 600}   # JPEG colour, PNG depth: ~1.5 MB/s at 640x480, 5 Hz

  # -- what a person sees ------------------------------------------------------------------------
  - name: monitor
    run: rowpilot.drivers.monitor
    params: {picture: out/view.png}
    inputs: {state: state, fix: gnss/fix, cmd: steer/cmd, truth: sim/truth, rgb: camera/rgb,
             info: camera/info, rows: rows, bolls: bolls, edge: edge, headland: headland, front: front/rgb}

profiles:
  # On the rover: the simulator's drivers give way to the hardware ones.
  vehicle:
    clock: wall
    nodes:
      sim_steer: null
      sim_gnss: null
      front_camera: null       # one OAK-D; a second camera's keys here bring the headland turns back
      headland: null
      pilot: {inputs: {state: state}}   # no headland node: it follows its line past the row end
      camera: {run: rowpilot.drivers.oakd, params: {width: 1280, height: 720, fps: 30},
                   outputs: {rgb: camera/rgb, depth: camera/depth, info: camera/info}, inputs: {}}
      gnss: {params: {port: /dev/ttyACM0, baud: 115200}}
      steer: {params: {port: /dev/ttyUSB0, baud: 38400}}
      monitor: {inputs: {state: state, fix: gnss/fix, cmd: steer/cmd, rgb: camera/rgb, info: camera/info,
                         rows: rows, bolls: bolls, edge: edge}}

  # Nobody else can steer (docs/deploy.md): every Zenoh link logs in, the hub is a router whose access
  # control is generated from this graph (only the pilot may put steer/cmd; each node exactly its keys).
  # Only the steer driver reads steer/cmd here: the fuser predicts without it, the monitor shows no command.
  #   rowpilot secrets graph.yaml --profile secure      # once: secrets/users.txt (random passwords, 0600)
  #   rowpilot launch graph.yaml --profile secure
  secure:
    bus:
      secure: {users: secrets/users.txt, viewers: [tools, base, recorder]}   # the recorder reads all but steer/cmd
    nodes:
      fuser: {inputs: {fix: gnss/fix, rows: rows}}
      monitor: {inputs: {state: state, fix: gnss/fix, truth: sim/truth, rgb: camera/rgb,
                         info: camera/info, rows: rows, bolls: bolls, edge: edge}}

  # Host stereo instead of the camera's own depth (a camera without on-device depth): the simulator
  # renders a left/right pair and the stereo node (OpenCV SGBM) makes the depth the other nodes read.
  #   rowpilot launch graph.yaml --profile stereo
  stereo:
    nodes:
      camera: {outputs: {left: camera/left, right: camera/right, left_info: camera/left_info,
                         right_info: camera/right_info, truth: sim/truth}}
      stereo:
        run: rowpilot.nodes.stereo
        params: {rectify: false}   # the simulator's pair is ideal, already rectified
        inputs: {left: camera/left, right: camera/right, left_info: camera/left_info,
                 right_info: camera/right_info}
        outputs: {depth: camera/depth, rgb: camera/rgb, info: camera/info}
