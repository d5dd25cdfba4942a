# The station with Drake's own iiwa14 and WSG 50 (the drake_models package) in place of our arm and
# gripper; everything else is models/scenarios/default.yaml. The weld of the gripper on the flange
# is Drake's (examples and the manipulation course). Offline, name a local copy of drake_models:
#   grasp-station pick --config models/scenarios/drake_models.yaml --package-path drake_models=DIR
# The planner's gripper geometry and grasp frame are read from schunk_wsg_50_with_tip.sdf
# (station/sim/gripper_model.py): it has no grasp frame of its own. The detector is the one
# fine-tuned on this hand's labels (models/detector/DRAKE_WSG_MODEL_CARD.md); --weights overrides it.
directives:
- add_model: {name: table, file: "package://grasp_station/table.sdf"}
- add_weld: {parent: world, child: "table::table_top"}
- add_model:
    name: iiwa
    file: package://drake_models/iiwa_description/sdf/iiwa14_no_collision.sdf
- add_weld: {parent: world, child: "iiwa::iiwa_link_0"}
- add_model:
    name: wsg
    file: package://drake_models/wsg_50_description/sdf/schunk_wsg_50_with_tip.sdf
- add_weld:
    parent: iiwa::iiwa_link_7
    child: wsg::body
    X_PC:
      translation: [0, 0, 0.09]
      rotation: !Rpy {deg: [90, 0, 90]}
detector_weights: drake_wsg
