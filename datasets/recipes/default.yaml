# default: the quick dataset on the small world. Runs start on weekdays and the weekend between
# 07:00 and 19:00, with extra weight on the lunch hours so that the lobby arcs get well over 25
# traversals both inside and outside the lunch crowd (11:30-13:30 on weekdays).
name: default
description: wean-lobby, one simulated week of daytime runs (Mon 2024-03-04 .. Sun 2024-03-10).
world: wean-lobby
n_traces: 200
seed: 20240304
start_date: 2024-03-04   # a Monday
days: 7
time_of_day:
  - {from: "07:00", to: "19:00", weight: 0.6}
  - {from: "11:00", to: "14:00", weight: 0.4}
noise_scale: 1.0
explore: 0.5   # route noise of data collection: alternatives get traversals too
