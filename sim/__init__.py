"""rowpilot.sim: the field simulator (numpy/OpenCV only, no bus). See sim/README.md.

    from rowpilot.sim import make_field, rig_preset, render, truth
    field = make_field("cotton", seed=0)
    rig = rig_preset("seed000", 1280, 720)
    rgb, depth = render(field, field.start_pose(), rig, seed=0)
    t = truth(field, field.start_pose(), rig)
"""
from rowpilot.sim.field import Field, FieldParams, Patch, make_field, KINDS, DIFFICULTIES  # noqa: F401
from rowpilot.sim.camera import CameraRig, rig_preset, mount_transform, PRESETS  # noqa: F401
from rowpilot.sim.pose import Pose, T_field_vehicle  # noqa: F401
from rowpilot.sim.render import Renderer, render, render_pair, renderer_for  # noqa: F401
from rowpilot.sim.truth import truth, visible_bolls  # noqa: F401
from rowpilot.sim.vehicle import VehicleParams, VehicleState, step, turning_radius_m, antenna_position, antenna_velocity  # noqa: F401
from rowpilot.sim.gnss import GnssParams, GnssState, Degradation, PtyPort, epoch as gnss_epoch  # noqa: F401
from rowpilot.sim.clock import SimClock  # noqa: F401
from rowpilot.geodesy import enu_to_geodetic, geodetic_to_enu  # noqa: F401
