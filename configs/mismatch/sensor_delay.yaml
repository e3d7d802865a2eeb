# Held-out type: every measured signal (encoders, F/T, motion capture, load cell) one extra
# physics step (1 ms) late.
name: sensor_delay
description: "One extra physics step (1 ms) of delay on every measured signal"
plant: {sensor_delay_steps: 1}
