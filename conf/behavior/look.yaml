name: look
folder: look
