# Thesis figs. 4.5 and 5.3: inverse-dynamics motion loop only (internal and object loops pass through).
name: motion_only
description: "Motion loop only (K_p=100, K_v=12)"
internal: {enabled: false}
object: {enabled: false}
