# Thesis fig. D.2 with the measured-contact-force variant of the object impedance (controllers.md §3):
# the desired contact force h_ext,d is the wall load cell's reading instead of the model at x_od.
name: motion_object_measured
description: "Motion + object impedance, measured contact force variant"
internal: {enabled: false}
object: {enabled: true, form: measured}
