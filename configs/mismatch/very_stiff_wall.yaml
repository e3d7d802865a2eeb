# Held-out value: the wall is three times as stiff as the controller assumes (3e4 against 1e4 N/m).
name: very_stiff_wall
description: "Plant wall stiffness 3e4 N/m; the controller assumes 1e4 N/m"
plant: {wall_stiffness: 30000.0}
