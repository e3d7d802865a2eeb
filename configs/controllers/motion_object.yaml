# Thesis fig. D.2: motion + object impedance (internal loop off).
name: motion_object
description: "Motion + object impedance (5 Hz, critically damped)"
internal: {enabled: false}
object: {enabled: true, form: model}
