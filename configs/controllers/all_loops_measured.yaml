# Thesis fig. 5.4 with the measured-contact-force variant of the object impedance (controllers.md §3).
name: all_loops_measured
description: "All loops, object impedance driven by the measured contact force"
internal: {enabled: true}
object: {enabled: true, form: measured}
