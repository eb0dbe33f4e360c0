name: pitch
