# Deployments of the posekit study flow on a process work pool.
#
# From the repository root (the pull step below records it as the flow's working folder),
# with posekit installed editable from it (`pip install -c constraints.txt -e .`): a worker
# loads each entrypoint as a file from there, and flows/study.py imports posekit.flows.*,
# which only the editable install maps to this checkout's flows/ and tasks/ folders.
#   prefect work-pool create posekit-process --type process
#   prefect deploy --prefect-file deployments/prefect.yaml --all
#   prefect worker start --pool posekit-process
#   prefect deployment run 'posekit-study/smoke'
# Every parameter (profile or config path, store URL, workers, runner) shows in the UI and
# can be edited there or per run (`prefect deployment run ... --param store_url=s3://...`).
name: posekit
prefect-version: 3.9.4

build: null
push: null
pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $PWD }}"

definitions:
  work_pool: &process_pool
    name: posekit-process
    work_queue_name: default
    job_variables:
      env:
        PREFECT_SERVER_ANALYTICS_ENABLED: "false"

deployments:
  - name: quick-weekly
    description: The quick profile (the paper grid with cut budgets), every Monday 03:00 UTC.
    entrypoint: flows/study.py:study
    tags: [posekit, quick]
    parameters:
      profile: quick
      config_path: null
      store_url: ./artifacts
      workers: null
      runner: process
    work_pool: *process_pool
    schedules:
      - cron: "0 3 * * 1"
        timezone: UTC
        active: true

  - name: paper
    description: The paper profile (the full study grid at full budgets), on demand.
    entrypoint: flows/study.py:study
    tags: [posekit, paper]
    parameters:
      profile: paper
      config_path: null
      store_url: ./artifacts
      workers: null
      runner: process
    work_pool: *process_pool
    schedules: []

  - name: smoke
    description: The smoke profile (every stage in about a minute), on demand; used by the tests.
    entrypoint: flows/study.py:study
    tags: [posekit, smoke]
    parameters:
      profile: smoke
      config_path: null
      store_url: ./artifacts
      workers: null
      runner: process
    work_pool: *process_pool
    schedules: []
