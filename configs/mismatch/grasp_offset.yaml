# Held-out type: both grasps sit 2 mm further along +z (towards the wall) on the sphere than
# nominal; the commanded internal wrench is planned for the nominal grasp points.
name: grasp_offset
description: "Both grasp points 2 mm off along the sphere (+z, object frame)"
plant: {grasp_offset: [[0.0, 0.0, 0.002], [0.0, 0.0, 0.002]]}
