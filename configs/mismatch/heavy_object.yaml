# The grasped sphere weighs 0.5 kg instead of 0.1 kg (the cascade does not model the object's
# dynamics: its measured wrenches compensate them, but the impacts and the internal loop feel it).
name: heavy_object
description: "Plant object mass 0.5 kg (nominal 0.1 kg)"
plant: {object_mass: 0.5}
