# beyond: each option beyond the reference study's method against the reference setting, on the
# same experts and references, on the three envs (docs/beyond.md). Budgets are
# quick's (cells 20k steps, 2 seeds), so every number is a
# short-training number; the point is the comparison within a row, not the level.
#
# The experts, references, expert evaluations and the `reference` group's cells have exactly
# quick's parameters: into a store that holds a quick study they are all cached.
#
#   reference  fixed index, simulator rate, pose reward only, plain observation
#   phase      the phase-aligned index, window 2 frames per step (no clock bound)
#   observed   the policy also observes the root-relative keypoints and their visibility;
#              the corruption reaches the reward, the observation or both
#   hybrid     Humanoid-v5: pose reward + env reward / 5 (its healthy reward is 5 per step)
#   sweep      the dropout sweep at the simulator's rate and at 60, 30 and 15 Hz cameras
name: beyond
envs: [Walker2d-v5, Hopper-v5, Humanoid-v5]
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
groups:
  - name: reference
    budget: 20000
    conditions: [clean, dropout-zero p=0.3, dropout-masked p=0.3]
  - name: phase
    budget: 20000
    conditions: [clean, dropout-masked p=0.3]
    reward: {phase: {window: 2}}
  - name: observed
    budget: 20000
    observe: keypoints
    conditions: [clean, "observation: dropout-zero p=0.3", "both: dropout-zero p=0.3"]
  - name: hybrid
    budget: 20000
    envs: [Humanoid-v5]
    conditions: [clean, dropout-masked p=0.3]
    reward: {hybrid: {w_pose: 1.0, w_task: 1.0, scale: 5.0}}
evaluation: {seeds: [10000, 10001, 10002, 10003, 10004]}
sweep: {rules: [zero, masked, hold], rates: [0.1, 0.2, 0.3, 0.5, 0.7], seeds: [0, 1, 2, 3, 4],
        camera_rates: [60, 30, 15]}
training: {checkpoint_every: 10000, log_every: 10000}
report:
  notice: >-
    Beyond study: options beyond the reference study's method, each against the reference
    setting on the same experts and references, at quick's budgets (cells 20k steps, 2 seeds).
    Differences within a table are the finding; absolute levels are short-training levels.
  mitigation: null
  trajectories: []
  differences:
    - {a: dropout-masked, b: dropout-zero}
    - {a: dropout-zero, b: clean}
  comparisons:
    - name: fig_phase
      title: Phase-aligned reference index against the fixed index
      explains: >-
        The phase group scores each step against the best-matching reference frame in a
        forward window of 2 frames per step; the reference group against frame t. Both are
        evaluated the same way: the fixed-index keypoint MSE, and the time-warped one (DTW),
        which forgives timing.
      pairs:
        - {a: phase/clean, b: reference/clean}
        - {a: phase/dropout-masked p=0.3, b: reference/dropout-masked p=0.3}
    - name: fig_observation
      title: Corrupted observations
      explains: >-
        The observed group's policies also observe the root-relative keypoints and their
        visibility. Rows: observing clean keypoints against the plain observation; zero-imputed
        dropout in the observation alone (the reward clean) against clean; and the same
        corruption in both channels against the reward channel alone.
      pairs:
        - {a: observed/clean, b: reference/clean}
        - {a: "observed/observation: dropout-zero p=0.3", b: observed/clean}
        - {a: "observed/both: dropout-zero p=0.3", b: reference/dropout-zero p=0.3}
    - name: fig_hybrid
      title: Hybrid reward on Humanoid-v5
      explains: >-
        Pose reward plus the env's reward divided by 5 (Humanoid-v5's healthy reward per step),
        against the pose reward alone: does task progress keep the body up longer?
      envs: [Humanoid-v5]
      pairs:
        - {a: hybrid/clean, b: reference/clean}
        - {a: hybrid/dropout-masked p=0.3, b: reference/dropout-masked p=0.3}
