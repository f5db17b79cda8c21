# noisy: the default dataset with twice the sensor and dead-reckoning noise (World.noise.scaled(2)),
# for the simulator and for the model the navigation module records. Same seed as default, so run i
# starts at the same time with the same run seed as default-<i>: the two datasets differ by noise.
name: noisy
description: wean-lobby, as default but with the noise model scaled by 2.
world: wean-lobby
n_traces: 200
seed: 20240304
start_date: 2024-03-04   # a Monday
days: 7
time_of_day:
  - {from: "07:00", to: "19:00", weight: 0.6}
  - {from: "11:00", to: "14:00", weight: 0.4}
noise_scale: 2.0
explore: 0.5   # route noise of data collection, as in default
