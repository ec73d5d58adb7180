tasks:
- experimental_box:hinge_close
- experimental_box:slider_open
selections:
- explore
- success_unsolved
- random
interactions:
- adaptive
- where2act
- vatmart
seeds:
- 0
- 1
- 2
generations: 20
batch_size: 64
sampler: uniform
robot: panda
out: /work/runs/study_b64_default
jobs: 2
checkpoint_every: 5
sim_backend: physx_cpu
