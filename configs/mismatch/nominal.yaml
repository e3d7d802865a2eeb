# The plant equals the controller's model (no mismatch): the reference for "no more than 5% worse".
name: nominal
description: "No mismatch: the plant is the nominal scene the cascade's models describe"
