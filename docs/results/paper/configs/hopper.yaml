# The Hopper-v5 part of the paper profile (same nodes and keys as `paper`; only the
# report differs). Written by docs/results/paper/configs/parts.py.
name: paper-hopper
envs:
- Hopper-v5
experts:
  Hopper-v5:
    budget: 500000
    seed: 0
    algo: ppo
    ppo:
      n_steps: 1024
      batch_size: 64
      n_epochs: 10
      learning_rate: 0.0003
      gamma: 0.99
      gae_lambda: 0.95
      clip_range: 0.2
      ent_coef: 0.0
      vf_coef: 0.5
      max_grad_norm: 0.5
      policy_kwargs: {}
    sac:
      learning_rate: 0.0003
      buffer_size: 1000000
      learning_starts: 10000
      batch_size: 256
      tau: 0.005
      gamma: 0.99
      train_freq: 1
      gradient_steps: 1
      net_arch:
      - 256
      - 256
    normalize: false
    norm_reward: false
    selection:
      evaluations: 20
      seeds:
      - 20000
      - 20001
      - 20002
      - 20003
      - 20004
    deviation: ''
    path: null
    vecnormalize: null
reference:
  length: 1000
  seed: 0
reward:
  alpha: 5.0
  weights: null
  terminate_on_reference_end: true
seeds:
- 0
- 1
- 2
ppo:
  n_steps: 1024
  batch_size: 64
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: {}
groups:
- name: main
  budget: 200000
  envs:
  - Hopper-v5
  conditions:
  - clean
  - jitter sigma=0.05
  - jitter sigma=0.1
  - dropout-hold p=0.1
  - dropout-hold p=0.3
  - dropout-zero p=0.3
  - dropout-masked p=0.3
  - bias-feet b=0.05
  - bias-feet b=0.1
  seeds: null
  condition_seeds:
    clean:
    - 0
    - 1
    - 2
    - 3
    - 4
    - 5
    - 6
    - 7
    - 8
    - 9
    dropout-zero p=0.3:
    - 0
    - 1
    - 2
    - 3
    - 4
    - 5
    - 6
    - 7
    - 8
    - 9
    dropout-masked p=0.3:
    - 0
    - 1
    - 2
    - 3
    - 4
    - 5
    - 6
    - 7
    - 8
    - 9
  condition_envs: {}
  expert_seed: null
  ppo: null
  reward:
    phase: null
    camera_hz: null
    hybrid: null
  observe: plain
evaluation:
  seeds:
  - 10000
  - 10001
  - 10002
  - 10003
  - 10004
sweep:
  rules:
  - zero
  - masked
  - hold
  - rescaled
  rates:
  - 0.1
  - 0.2
  - 0.3
  - 0.5
  - 0.7
  seeds:
  - 0
  - 1
  - 2
  - 3
  - 4
  - 5
  - 6
  - 7
  - 8
  - 9
  camera_rates:
  - 60.0
  - 30.0
  - 15.0
training:
  checkpoint_every: 50000
  log_every: 10000
  retries: 0
videos:
  enabled: true
  width: 320
  height: 320
  fps: 30.0
  shadows: true
report:
  notice: null
  mitigation: null
  exclude_groups: null
  trajectories:
  - name: fig_walker_feet
    reference: Figure 5
    env: Walker2d-v5
    keypoints:
    - foot
    - foot_left
    conditions:
    - clean
    - dropout-zero p=0.3
    - dropout-masked p=0.3
    groups:
    - followup
    - main
    after: mitigation
    title: foot trajectories (both feet)
    shows: null
  - name: fig_humanoid_arm
    reference: Figure 6
    env: Humanoid-v5
    keypoints:
    - right_lower_arm
    conditions:
    - clean
    - bias-arms
    groups:
    - main
    - arms
    after: conditions
    title: arm trajectories
    shows: clean vs arm-bias training, with the reference
  differences:
  - a: dropout-masked
    b: dropout-zero
    metrics:
    - spearman
    - keypoint_mse
    - pose_return
    - env_return
  - a: dropout-zero
    b: clean
    metrics:
    - spearman
    - keypoint_mse
    - pose_return
    - env_return
  - a: dropout-rescaled
    b: dropout-zero
    metrics:
    - spearman
    - keypoint_mse
    - pose_return
    - env_return
  - a: dropout-masked
    b: dropout-rescaled
    metrics:
    - spearman
    - keypoint_mse
    - pose_return
    - env_return
  comparisons: []
  camera:
    p: 0.3
    advantage:
    - hold
    - masked
  learning_curves:
  - rollout/ep_trained_return_mean
  - rollout/ep_pose_clean_return_mean
  - rollout/ep_env_return_mean
  statistics:
    method: percentile
    level: 0.95
    resamples: 9999
    seed: 0
    permutations: 9999
    alpha: 0.05
    power: 0.8
    max_seeds: 10000
detector:
  width: 480
  height: 480
  fps: 30.0
  mode: tracking
  plane: side
  visibility_threshold: 0.5
  episodes: null
  max_frames: null
  shadows: true
  envs:
  - Hopper-v5
  alignment_seeds:
  - 0
  - 1
  - 2
  - 3
  - 4
  replay_blocks:
  - 10
