# The wall is twice as stiff as the controller (and the planner of the commanded penetration)
# assume: 2e4 N/m against 1e4 N/m.
name: stiff_wall
description: "Plant wall stiffness 2e4 N/m; the controller assumes 1e4 N/m"
plant: {wall_stiffness: 20000.0}
