name: drop
folder: low_drop
