"""The experiment online: a jsPsych site from the protocol, its server and the data import."""
