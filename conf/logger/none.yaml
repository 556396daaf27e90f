backend: ""
