tasks:
- experimental_box:hinge_close
- experimental_box:slider_open
selections:
- explore
- success_unsolved
- success
- random
interactions:
- adaptive
seeds:
- 0
- 1
- 2
generations: 20
batch_size: 1000
sampler: uniform
robot: panda
out: docs/results/study_b1000
jobs: 1
checkpoint_every: 1
sim_backend: physx_cpu
