name: press
folder: crush
