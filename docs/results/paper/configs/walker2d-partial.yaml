name: paper-walker2d-partial
envs:
- Walker2d-v5
experts:
  Walker2d-v5:
    budget: 1000000
    seed: 0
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
    normalize: false
    norm_reward: false
    selection:
      evaluations: 40
      seeds:
      - 20000
      - 20001
      - 20002
      - 20003
      - 20004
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
  envs: null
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
  ppo: null
- name: followup
  budget: 500000
  envs:
  - Walker2d-v5
  conditions:
  - clean
  - dropout-zero p=0.3
  seeds: null
  ppo: null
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
training:
  checkpoint_every: 50000
  log_every: 10000
  retries: 0
videos:
  enabled: false
  width: 320
  height: 320
  fps: 30.0
  shadows: true
report:
  notice: 'Partial: the Walker2d-v5 main group (200k steps) and the follow-up group''s
    clean and dropout-zero cells (500k steps) of the paper study, made while its dropout-masked
    follow-up cells were still training.'
  mitigation: null
  exclude_groups: null
  trajectories:
  - name: fig5_walker_feet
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
    - main
    after: mitigation
    title: foot trajectories (both feet)
    shows: null
  - name: fig6_humanoid_arm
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
  learning_curves:
  - rollout/ep_trained_return_mean
  - rollout/ep_pose_clean_return_mean
  - rollout/ep_env_return_mean
  statistics:
    method: percentile
    level: 0.95
    resamples: 9999
    seed: 0
