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
    nice: -5                   # the control chain first on a loaded machine (needs root; else said once)
    # real time, but never ahead of the camera: on a loaded machine the world waits (up to 1 s a
    # frame) for the camera's frame that is due, so the rows and the row end are seen in time
    # and the front camera's (the row end: seen late, the rover drove past it at real time); the
    # rover starts on the field's first pass, between rows 0 and 1 (pass k is 2k rows further left)
    params: {<<: *field, link: /tmp/rowpilot-sim/steer, lockstep_period_s: 0.2,
             lockstep_periods_s: {camera_truth_front: 0.5}, start_offset_m: -2.742}
    inputs: {camera_truth: sim/truth, camera_truth_front: sim/front_truth}
    outputs: {clock: clock, pose: sim/pose}
  - name: sim_gnss
    run: rowpilot.drivers.sim_gnss
    nice: -5                   # the control chain first on a loaded machine (needs root; else said once)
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
    params: {<<: *field, rig: seed002-headland, width: 320, height: 240, rate_hz: 2, frame_id: front,
             truth_bolls: false}
    inputs: {pose: sim/pose}
    outputs: {rgb: front/rgb, depth: front/depth, info: front/info, truth: sim/front_truth}
    hang_timeout_s: 15

  # -- the real drivers, reading the simulator's ptys exactly as they read a receiver and a controller
  - name: gnss
    run: rowpilot.drivers.gnss
    nice: -5                   # the control chain first on a loaded machine (needs root; else said once)
    params: {port: /tmp/rowpilot-sim/gnss}
    outputs: {fix: gnss/fix}
  - name: steer
    run: rowpilot.drivers.steer
    nice: -5                   # the control chain first on a loaded machine (needs root; else said once)
    # the stop must be on the wire <= 200 ms after the last command (issue 20): 150 ms + the loop
    params: {port: /tmp/rowpilot-sim/steer, watchdog_s: 0.15}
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
    # row ends from canopy height (plant gaps are no end); left into the next pass, right on the way back.
    # Two rows ending within 0.75 m make a headland where they are 60 % of the rows seen: on the
    # field's outer passes only three rows are in view, and on hard fields (the last plants missing)
    # the third often ends metres early; with the defaults (3 rows, 0.5 m) 4 of 35 approaches on
    # hard seeds 5-9 saw no row end and the rover stopped there; with these 0 of 35, no false end
    # along 60 m rows (`rowpilot eval approach`; nodes/headland/README.md, "Ragged row ends")
    params: {row_spacing_m: 1.828, crop_feature: height, turn: alternate-left, agree_m: 0.75, min_rows: 2}
    inputs: {rgb: front/rgb, depth: front/depth, info: front/info, state: state}
    outputs: [headland]

  # -- guidance --------------------------------------------------------------------------------
  - name: fuser
    run: rowpilot.nodes.fuser
    nice: -5                   # the control chain first on a loaded machine (needs root; else said once)
    # follow the rows the camera sees (they wander off the AB line); their noise is learned online
    # from the 2 cm / 0.02 rad floor (`rowpilot eval guidance --vision detector`: outage 1.00 cm
    # RMS; trusting them only 0.10 / 0.10: 2.39)
    # follow_max_offset_m: the rows may wander this far off the AB line (hard fields: 0.375 m curves;
    # at 0.25 m the followed line was clamped 10-13 cm off the rows and a wheel ran over one)
    params: {guidance: ab, ab_a_lat_deg: 31.4667, ab_a_lon_deg: -83.5167,
             ab_b_lat_deg: 31.4667, ab_b_lon_deg: -83.5145, row_spacing_m: 0.914, follow: rows,
             follow_max_offset_m: 0.45}
    inputs: {fix: gnss/fix, rows: rows, cmd: steer/cmd}
    outputs: [state]
  - name: pilot
    run: rowpilot.nodes.pilot
    # commands at a steady 20 Hz on the clock, whatever the states' timing (react_to_state: a command
    # on each state made the gaps irregular), so that the steer watchdog below has 3 periods of slack
    nice: -5                   # the control chain first on a loaded machine (needs root; else said once)
    params: {passes: 4, rate_hz: 20, react_to_state: false,   # 4 passes, 3 turns; at the last row end it stops (reason done)
             turn_end_m: 2.5}   # the turn handed back 2.5 m before its path's end (1.0: the rover followed the path's
                                # last straight, 2-3 deg off curving rows, 1.5 m more: seeds 9-11 max 13-19 cm, with 2.5: 9-11)
    # at the row end it turns into the next pass; where no turn was planned (the row end not seen)
    # it stops 0.5 m after the rows are lost (reason row-end), on the last pass reason done
    inputs: {state: state, headland: headland, rows: rows}
    outputs: {cmd: steer/cmd}

  # -- every session recorded: `rowpilot info out/session_000.mcap`, `rowpilot replay ...` -------
  - name: recorder
    run: rowpilot.recorder
    nice: 5                    # after guidance and perception: it only watches
    params: {output: out/session.mcap, keys: ["rover/1/**"], frames_exclusive: true,
             image_format: jpeg, split_s: 600}   # JPEG colour, lossless zstd depth ("zdepth", recorder/README.md)

  # -- what a person sees ------------------------------------------------------------------------
  - name: monitor
    run: rowpilot.drivers.monitor
    nice: 5                    # after guidance and perception: it only watches
    params: {picture: out/view.png}
    inputs: {state: state, fix: gnss/fix, cmd: steer/cmd, truth: sim/truth, rgb: camera/rgb,
             info: camera/info, rows: rows, bolls: bolls, edge: edge, headland: headland, front: front/rgb}

profiles:
  # On the rover: the simulator's drivers give way to the hardware ones. One OAK-D: the headland node
  # reads it too and plans the turn where its view reaches the row end (a camera pitched up to see
  # 10 m ahead); where it does not (the README's 60° mount sees 0.3-2.5 m ahead), the pilot stops at
  # the row end and says so (reason row-end: no rows for 0.5 m driven). A field boundary stops it
  # before it leaves the field: --set 'pilot.boundary=[[lat, lon], ...]' or pilot.boundary_file=F.geojson.
  # `vehicle-sim` below is this profile against the simulator (tests/test_profiles.py drives it).
  vehicle:
    clock: wall
    nodes:
      sim_steer: null
      sim_gnss: null
      front_camera: null
      camera: {run: rowpilot.drivers.oakd, params: {width: 1280, height: 720, fps: 30},
                   outputs: {rgb: camera/rgb, depth: camera/depth, info: camera/info}, inputs: {}}
      headland: &one_camera_headland {inputs: {rgb: camera/rgb, depth: camera/depth, info: camera/info, state: state}}
      pilot: &one_camera_pilot {inputs: {state: state, headland: headland, rows: rows}}
      gnss: {params: {port: /dev/ttyACM0, baud: 115200}}
      steer: {params: {port: /dev/ttyUSB0, baud: 38400}}
      monitor: {inputs: {state: state, fix: gnss/fix, cmd: steer/cmd, rgb: camera/rgb, info: camera/info,
                         rows: rows, bolls: bolls, edge: edge, headland: headland}}

  # The vehicle profile against the simulator: one camera, the OAK-D (seed 002's, 2 m up, 60° down,
  # rowpilot.sim's seed002 rig) at 640x360, the headland node and the pilot wired as on the rover.
  # The field boundary here is the cotton field's rectangle (x -20..80 m, y -10..10 m).
  vehicle-sim:
    nodes:
      sim_steer: {inputs: {camera_truth: sim/truth}}   # the world waits for its one camera
      front_camera: null
      camera: {params: {rig: seed002, width: 640, height: 360, rate_hz: 5}}
      headland: *one_camera_headland
      pilot:
        <<: *one_camera_pilot
        params: {boundary: [[31.46660981, -83.51691045], [31.46660981, -83.51585821],
                            [31.46679019, -83.51585821], [31.46679019, -83.51691045]]}
      monitor: {inputs: {state: state, fix: gnss/fix, cmd: steer/cmd, truth: sim/truth, rgb: camera/rgb,
                         info: camera/info, rows: rows, bolls: bolls, edge: edge, headland: headland}}

  # Seed 002's soybean: ridges 1.1 m apart with three rows 0.225 m apart on each. The rover straddles
  # a furrow (a wheel in each furrow beside, clear of the rows: track 2.2 m); the rows node finds the rows with
  # seed 002 §2.4's centre lines (HSV green mask, ROI strips, fitLine). The fuser follows the AB line
  # (the furrow) and learns the rows' offset as a bias: at 640x360 from the furrow the centre-line
  # method's centre is 4-44 cm off (a ridge's three rows merge), too far off to steer by (follow
  # rows drove the rover 33 cm off in 16 s). The forward camera (seed 002's headland rig) finds the
  # row end with §2.4.1's green mask and the §2.5 arc / spline turn goes into the next furrow, 1.1 m over.
  soybean:
    nodes:
      sim_steer: {params: {kind: soybean, start_offset_m: -1.65, track_m: 2.2}}   # the first furrow (4 between the 5 ridges); a wheel in each furrow beside
      sim_gnss: {params: {kind: soybean}}
      camera: {params: {kind: soybean, rig: seed002, width: 640, height: 360}}
      front_camera: {params: {kind: soybean}}
      rows: {run: rowpilot.nodes.rows, params: {method: centreline}}
      bolls: null
      edge: null
      headland: {params: {crop_feature: green, row_spacing_m: 1.1}}
      fuser: {params: {ab_a_lat_deg: 48.87139505, ab_a_lon_deg: 125.4193000, ab_b_lat_deg: 48.87139505,
                       ab_b_lon_deg: 125.4220263, row_spacing_m: 1.1, follow: line}}   # row 0: the furrow at y = -0.55
      monitor: &no_bolls_monitor {inputs: {state: state, fix: gnss/fix, cmd: steer/cmd, truth: sim/truth, rgb: camera/rgb,
                                           info: camera/info, rows: rows, headland: headland, front: front/rgb}}

  # Seed 004's sugar beet: seedlings of 1-5 cm in rows 0.475 m apart, weeds and clods. The rows node
  # runs Pattern Hough on colour (TGI, the beet preset of `rowpilot eval rows`) and estimates the
  # rows' spacing within ±15 cm of the expected 0.475 m; the rover's wheels run between the rows,
  # the next pass is two rows over (0.95 m: the wheel tracks do not overlap the last pass's rows).
  beet:
    nodes:
      sim_steer: {params: {kind: beet}}
      sim_gnss: {params: {kind: beet}}
      camera: {params: {kind: beet, rig: seed004, width: 640, height: 360}}
      front_camera: {params: {kind: beet}}
      rows: {run: rowpilot.nodes.rows,
             params: {method: pattern, feature: colour, theta_range_deg: 20, colour_smooth_px: 1.0,
                      colour_threshold: noise, colour_noise_k: 3.0, keep_colour: 1.0, hough_score: excess,
                      min_pattern_cells: 150, expected_spacing_m: 0.475}}
      bolls: null
      edge: null
      headland: {params: {crop_feature: green, row_spacing_m: 0.95}}
      fuser: {params: {ab_a_lat_deg: 50.62030000, ab_a_lon_deg: 6.9848000, ab_b_lat_deg: 50.62030000,
                       ab_b_lon_deg: 6.9876261, row_spacing_m: 0.475}}
      monitor: *no_bolls_monitor

  # Seed 003's harvest: the combine (an 8 m header, the crop edge at its left divider, as `rowpilot
  # eval edge` drives it) follows the crop edge the edge node finds in the cab-roof camera's depth
  # (seed 003's elevation map, Bayes filter, Huber line): the fuser follows the line 4 m right of
  # the edge (follow edge; the edge curves 0.6 m off the straight AB line, so the offset may reach
  # 1 m). No turn is planned at the crop's end (no headland planner for a crop edge yet, and the
  # simulator does not cut the crop): the pilot stops there (no edge line for 2 m), done.
  # Wheat here; `harvest-rapeseed` is the same on rapeseed.
  harvest:
    nodes:
      sim_gnss: {params: &wheat {kind: harvest, crop: wheat}}
      sim_steer: {params: {<<: *wheat, start_offset_m: 0.0}, inputs: &one_camera_lockstep {camera_truth: sim/truth}}
      camera: {params: {<<: *wheat, rig: seed003, width: 640, height: 512}}
      front_camera: null
      rows: null
      bolls: null
      headland: null
      edge: &harvest_edge {params: {crop_side: left}}
      fuser: &harvest_fuser
        params: {ab_a_lat_deg: 49.44466403, ab_a_lon_deg: 7.7517000, ab_b_lat_deg: 49.44466403,
                 ab_b_lon_deg: 7.7544579, row_spacing_m: 8.0, edge_offset_m: 4.0, follow: edge,
                 follow_max_offset_m: 1.0, use_rows: false}
        inputs: {fix: gnss/fix, edge: edge, cmd: steer/cmd}
      # one strip: done at the crop's end, where no edge line comes for 2 m (a frame or two without
      # one is no end: at 5 Hz the edge node leaves out a line now and then)
      pilot: &harvest_pilot {params: {passes: 1, rows_lost_stop_m: 2.0}, inputs: {state: state, rows: edge}}
      monitor: &harvest_monitor {inputs: {state: state, fix: gnss/fix, cmd: steer/cmd, truth: sim/truth,
                                          rgb: camera/rgb, info: camera/info, edge: edge}}
  harvest-rapeseed:
    nodes:
      sim_gnss: {params: &rapeseed {kind: harvest, crop: rapeseed}}
      sim_steer: {params: {<<: *rapeseed, start_offset_m: 0.0}, inputs: *one_camera_lockstep}
      camera: {params: {<<: *rapeseed, rig: seed003, width: 640, height: 512}}
      front_camera: null
      rows: null
      bolls: null
      headland: null
      edge: *harvest_edge
      fuser: *harvest_fuser
      pilot: *harvest_pilot
      monitor: *harvest_monitor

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
