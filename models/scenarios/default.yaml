# Today's station written out in Drake's scenario form (examples/hardware_sim, the manipulation
# course's MakeHardwareStation), plus the project's own sections (scene, robot, package_paths,
# hardware, detector_camera). StationConfig() is this file (tests/test_scenario.py); --config takes
# any subset of it over these defaults: a map (cameras, model_drivers, lcm_buses) merges key by
# key, a list (directives) is replaced whole.
#
# directives: our models, package://grasp_station = models/ (models/package.xml). The camera's
# housing is welded at each camera's X_PB by the builder (one place for the camera pose), and the
# objects come from `scene`.
directives:
- add_model:
    file: package://grasp_station/table.sdf
    name: table
- add_weld:
    parent: world
    child: table::table_top
- add_model:
    file: package://grasp_station/iiwa14.sdf
    name: iiwa
- add_weld:
    parent: world
    child: iiwa::iiwa_link_0
- add_model:
    file: package://grasp_station/wsg50.sdf
    name: wsg
- add_weld:
    parent: iiwa::iiwa_link_ee
    child: wsg::body
# model_drivers: Drake's drivers. In the trials their simulated systems with the ports of
# MakeHardwareStation (iiwa.position, iiwa.state_estimated, wsg.position, ...); in the simulated
# cell (and on a real robot) the same drivers behind LCM on lcm_buses. kp 100 (Drake: kd = 20, ki
# = 1) and the WSG's 200 N/m command gain are the gains the station was tuned with.
model_drivers:
  iiwa: !IiwaDriver
    hand_model_name: wsg
    ext_joint_filter_tau: 0.01
    desired_kp_gains: [100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0]
    control_mode: position_only
    lcm_bus: default
    lcm_status_period: 0.005
  wsg: !SchunkWsgDriver
    pid_gains: [200.0, 0.0, 5.0]
    lcm_bus: default
cameras:
  camera:
    width: 640
    height: 480
    focal:
      x: 615.0
      y: 615.0
    clipping_near: 0.01
    clipping_far: 10.0
    z_near: 0.1
    z_far: 2.0
    X_PB:
      translation: [0.55, 0.0, 0.8]
      rotation: !Rpy
        deg: [180.0, 0.0, -90.0]
    X_BC:
      translation: [0.0, 0.0, 0.0]
      rotation: {}
    X_BD:
      translation: [0.0, 0.0, 0.0]
      rotation: {}
    renderer_name: vtk
    renderer_class: !RenderEngineVtkParams
      default_clear_color: [0.8, 0.8980392156862745, 1.0]
      lights: []
      cast_shadows: false
      shadow_map_size: 256
      force_to_pbr: false
      gltf_extensions:
        KHR_texture_basisu:
          warn_unimplemented: false
      backend: ''
    background:
      rgba: [0.8, 0.898, 1.0, 1.0]
    name: camera
    fps: 10.0
    capture_offset: 0.0
    output_delay: 0.0
    rgb: true
    depth: true
    label: true
    show_rgb: false
    do_compress: true
    lcm_bus: default
# lcm_buses: memq://null is Drake's opt-out (nothing published); hardware mode and the simulated
# cell name a real bus here (udpm://239.255.76.67:7667?ttl=0 on a robot's network, memq:// in tests).
lcm_buses:
  default:
    lcm_url: memq://null
    channel_suffix: ''
    defer_initialization: false
plant_config:
  time_step: 0.002
  use_sampled_output_ports: true
  penetration_allowance: 0.0002
  stiction_tolerance: 0.0001
  contact_model: point
  discrete_contact_approximation: sap
  sap_near_rigid_threshold: 1.0
  contact_surface_representation: polygon
  adjacent_bodies_collision_filters: true
visualization:
  lcm_bus: default
  publish_period: 0.015625
  publish_illustration: true
  default_illustration_color:
    rgba: [0.9, 0.9, 0.9, 1.0]
  publish_proximity: true
  default_proximity_color:
    rgba: [0.8, 0.0, 0.0, 1.0]
  initial_proximity_alpha: 0.5
  publish_contacts: true
  publish_inertia: true
  enable_meshcat_creation: true
  delete_on_initialization_event: true
  enable_alpha_sliders: false
scene:
  objects: [household]
  count: 5
  seed: 0
  object_scale: 1.0
  workspace_center: [0.55, 0.0]
  workspace_size_m: 0.32
  drop_height_m: 0.01
  settle_max_time_s: 3.0
  settle_speed_tol: 0.002
  table_rgba: [0.62, 0.5, 0.38, 1.0]
robot:
  include: true
  iiwa_home_q: [0.0, -0.433, 0.0, -1.881, 0.0, 1.566, 0.0]
  wsg_home_opening_m: 0.107
  wsg_force_limit_n: 40.0
package_paths: {}
# hardware: what hardware mode may do with a real robot (station/loop/safety.py).
hardware:
  first_status_timeout_s: 5.0
  status_timeout_s: 0.25
  velocity_fraction: 0.9
  joint_margin_rad: 0.05
  workspace_min_m: [0.15, -0.45, 0.0]
  workspace_max_m: [0.85, 0.45, 0.8]
detector_camera: camera
# the detector source's checkpoint: a shipped name (models/detector/NAME.pt) or a path; --weights
# overrides it
detector_weights: default

