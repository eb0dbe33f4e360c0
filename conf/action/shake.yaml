name: shake
