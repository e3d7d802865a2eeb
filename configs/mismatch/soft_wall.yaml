# The wall is half as stiff as assumed: 5e3 N/m against 1e4 N/m.
name: soft_wall
description: "Plant wall stiffness 5e3 N/m; the controller assumes 1e4 N/m"
plant: {wall_stiffness: 5000.0}
