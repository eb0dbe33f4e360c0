name: hold
folder: hold
