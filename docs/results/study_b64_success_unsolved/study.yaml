tasks:
- experimental_box:hinge_close
selections:
- success_unsolved
interactions:
- adaptive
seeds:
- 0
- 1
- 2
generations: 20
batch_size: 64
robot: panda
out: docs/results/study_b64_success_unsolved
jobs: 1
checkpoint_every: 5
sim_backend: physx_cpu
