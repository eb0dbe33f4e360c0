name: push
folder: push
