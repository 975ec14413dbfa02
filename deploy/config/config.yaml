# /etc/appliance/config.yaml for an installed appliance: only what differs from the
# packaged defaults (see appliance/config.yaml for every key).
api:
  host: 127.0.0.1
  port: 8321
  keys_file: /etc/appliance/api-keys.json
store:                     # store.path comes from the unit, beside its StateDirectory=
  max_age_hours: 24
