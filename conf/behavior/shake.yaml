name: shake
folder: shake
