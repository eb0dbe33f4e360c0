# Lightning DDP; on CPU `trainer.accelerator=cpu trainer.devices=2` runs two processes on one machine.
defaults:
  - default
strategy: ddp
devices: 2
