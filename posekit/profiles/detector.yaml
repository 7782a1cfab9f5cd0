# detector: a real pose estimator in the loop (docs/detector.md). MediaPipe Pose runs
# on offscreen renders of each env's expert in its clean evaluation episodes (480x480, ~30 fps,
# tracking mode); its errors against the simulator's truth are measured, two corruption models
# are fitted to them (detector-fitted: a parametric composition of posekit families;
# detector-replay: the measured error tracks resampled in blocks of 10 camera frames), and cells
# train under them next to clean and synthetic conditions. Humanoid-v5 first; Walker2d-v5 and
# Hopper-v5 too, where the estimator mostly fails to see the capsule body (that is measured and
# reported, not hidden). Needs the `detector` extra (`pip install -e ".[detector]"`).
#
# The experts, references and expert evaluations have exactly quick's parameters: into a store
# that holds a quick or beyond study they are cached. Cells at quick's budgets (20k, 2 seeds).
name: detector
envs: [Humanoid-v5, Walker2d-v5, Hopper-v5]
experts:
  Walker2d-v5: {budget: 200000}
  Hopper-v5: {budget: 100000}
  Humanoid-v5:
    budget: 200000
    normalize: true
    norm_reward: true
    ppo:
      n_steps: 512
      batch_size: 256
      gamma: 0.95
      learning_rate: 3.56987e-05
      ent_coef: 0.00238306
      clip_range: 0.3
      n_epochs: 5
      gae_lambda: 0.9
      max_grad_norm: 2.0
      vf_coef: 0.431892
      policy_kwargs: {log_std_init: -2, ortho_init: false, activation_fn: relu,
                      net_arch: {pi: [256, 256], vf: [256, 256]}}
reference: {length: 1000, seed: 0}
reward: {alpha: 5.0}
seeds: [0, 1]
ppo: {n_steps: 1024, batch_size: 64, n_epochs: 10, learning_rate: 0.0003, gamma: 0.99,
      gae_lambda: 0.95, clip_range: 0.2, ent_coef: 0.0}
detector: {width: 480, height: 480, fps: 30, mode: tracking}
groups:
  - name: main
    budget: 20000
    conditions: [clean, jitter sigma=0.05, dropout-masked p=0.3, detector-fitted,
                 detector-replay block=10]
evaluation: {seeds: [10000, 10001, 10002, 10003, 10004]}
sweep: {rules: [zero, masked, hold], rates: [0.1, 0.2, 0.3, 0.5, 0.7], seeds: [0, 1, 2, 3, 4]}
training: {checkpoint_every: 10000, log_every: 10000}
report:
  notice: >-
    Detector study: MediaPipe Pose on rendered MuJoCo bodies, its errors measured against the
    simulator's truth and corruption models fitted to them, at quick's budgets (cells 20k
    steps, 2 seeds). The rendered capsule body is not a person.
  mitigation: null
  trajectories: []
  differences:
    - {a: detector-fitted, b: clean}
    - {a: detector-replay, b: clean}
