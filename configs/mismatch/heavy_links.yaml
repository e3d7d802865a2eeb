# Every link mass and inertia of the plant's arms +20%; the controller's Pinocchio model keeps the
# nominal values (its gravity and inertia compensation are 20% short).
name: heavy_links
description: "Plant link masses and inertias +20% against the controller's model"
plant: {link_mass_factor: 1.2}
