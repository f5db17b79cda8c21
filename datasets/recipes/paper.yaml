# paper: the experiment of Haigh & Veloso section 6.1 - 651 runs of the fixed tour over two
# simulated weeks in the exposition world. Half of the runs start overnight (23:00-04:00, when
# corridor 3 is obstructed Mon/Wed/Fri 00:00-03:00 and other days 01:00-02:00), the rest spread
# over the day, so that corridor 3 gets many traversals inside and outside its obstructed hours.
name: paper
description: exposition, 651 tours over two weeks (Mon 2024-03-04 .. Sun 2024-03-17), half overnight.
world: exposition
n_traces: 651
seed: 1998
start_date: 2024-03-04   # a Monday
days: 14
time_of_day:
  - {from: "23:00", to: "24:00", weight: 0.1}
  - {from: "00:00", to: "04:00", weight: 0.4}
  - {from: "04:00", to: "23:00", weight: 0.5}
noise_scale: 1.0
