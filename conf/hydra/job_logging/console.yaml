# Python logging for evaluate.py: the console only, so that a mistyped run_dir leaves no folder behind;
# mmnet.evaluate adds <run_dir>/report/evaluate.log once it has found the run's results.
version: 1
formatters:
  simple:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stdout
root:
  level: INFO
  handlers: [console]
disable_existing_loggers: false
