name: poke
folder: poke
