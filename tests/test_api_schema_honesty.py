"""The OpenAPI schema promises no more than the server accepts, and the status says what
its values are (counts as integers)."""


def query_enum(operation: dict, name: str) -> list:
    parameter = next(p for p in operation["parameters"] if p["name"] == name)
    return parameter["schema"]["enum"]


def test_ply_is_offered_for_depth_only(service, finished_capture):
    paths = service.get("/openapi.json").json()["paths"]
    depth = paths["/v1/captures/{capture_id}/depth"]["get"]
    others = paths["/v1/captures/{capture_id}/{artifact}"]["get"]
    assert sorted(query_enum(depth, "format")) == ["npy", "ply", "png", "tiff"]
    assert sorted(query_enum(others, "format")) == ["npy", "png", "tiff"]
    artifact = next(p for p in others["parameters"] if p["name"] == "artifact")["schema"]
    assert "depth" not in artifact["enum"] and "normals" in artifact["enum"]
    base = f"/v1/captures/{finished_capture['id']}"
    assert service.get(base + "/depth", params={"format": "ply"}).status_code == 200
    refused = service.get(base + "/normals", params={"format": "ply"})
    assert refused.status_code == 422 and "format" in refused.json()["detail"]
    assert service.get(base + "/normals", params={"format": "tiff"}).status_code == 200


def test_status_counts_are_integers(service):
    response = service.get("/v1/status")
    retention = response.json()["store"]["retention"]
    assert all(isinstance(retention[key], int) for key in ("keep_captures", "max_bytes", "min_free_bytes"))
    assert isinstance(retention["max_age_hours"], (int, float))
    assert '"keep_captures":200,' in response.text.replace(" ", "")


def test_the_calibration_schema_describes_what_an_install_checks(service):
    schemas = service.get("/openapi.json").json()["components"]["schemas"]
    document = schemas["CalibrationDocument"]
    assert {"format", "version", "created_utc", "leds"} <= set(document["required"])
    led = schemas["CalibrationLed"]
    assert led["required"] == ["led"] and led["properties"]["led"]["minimum"] == 1
    direction = led["properties"]["direction"]["anyOf"][0]
    assert direction["minItems"] == direction["maxItems"] == 3
    assert schemas["CalibrationLens"]["required"] == ["camera_matrix", "distortion"]
    # What the schema refuses is refused as the schema says (invalid_request), before the record check.
    no_leds = {"format": "fingerprint-calibration", "version": 1, "created_utc": "2026-12-12T10:00:00Z"}
    for document in (no_leds, {**no_leds, "leds": [{"led": 1, "direction": [0, 1]}]},
                     {**no_leds, "leds": [], "pixel_pitch_mm": -1}):
        refused = service.put("/v1/calibration", json={"document": document})
        assert refused.status_code == 422 and refused.json()["type"].endswith("/invalid_request"), refused.text


def test_the_store_s_and_the_download_slots_statuses_are_documented(service):
    # A capture whose job record cannot be kept (the store's folder gone) is a 503
    # storage_unavailable, one that does not fit a 507; every file download may be a 503
    # downloads_busy with Retry-After. None of them was in the schema.
    paths = service.get("/openapi.json").json()["paths"]
    assert {"503", "507"} <= set(paths["/v1/captures"]["post"]["responses"])
    downloads = ["/v1/captures/{capture_id}/capture.zip", "/v1/captures/{capture_id}/depth",
                 "/v1/captures/{capture_id}/{artifact}", "/v1/captures/{capture_id}/fingerprint",
                 "/v1/captures/{capture_id}/template", "/v1/enrolments/{enrolment_id}/transaction.an2"]
    for path in downloads:
        busy = paths[path]["get"]["responses"]["503"]
        assert "downloads_busy" in busy["description"] and "Retry-After" in busy["headers"], path
    for path, method in (("/v1/captures/{capture_id}", "delete"), ("/v1/calibration", "put")):
        assert "storage_unavailable" in paths[path][method]["responses"]["503"]["description"], path


def test_a_frame_number_is_documented_as_an_integer_from_0_to_64(service):
    frame = service.get("/openapi.json").json()["paths"]["/v1/captures/{capture_id}/frames/{n}"]["get"]
    schema = next(p for p in frame["parameters"] if p["name"] == "n")["schema"]
    assert schema["type"] == "integer" and schema["minimum"] == 0 and schema["maximum"] == 64, schema
