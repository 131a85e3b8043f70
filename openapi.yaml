openapi: 3.0.3
info:
  title: wetgrip
  version: 0.1.0
  description: |
    Wet-grip (hysteresis friction) potential of road pavements from measured
    texture profiles. Jobs follow OGC API - Processes - Part 1 (1.0): the one
    process `wet-grip` runs the ERE chain's penetration and friction modules
    per velocity with Persson's theory beside them. Errors are RFC 9457
    problem details (`application/problem+json`); validation errors name the
    offending `field` and say the allowed range in the field's unit.

    Authentication: a server with API keys (`wetgrip keys create`) wants
    `Authorization: Bearer <key>` on every route but the landing page, its
    assets, the API description, health and `/session` (401 with
    `WWW-Authenticate` otherwise); each key is a tenant that sees its own
    profiles, materials and jobs and the built-ins (another tenant's id is
    a 404). A server on loopback without keys runs open. Requests whose
    Host or Origin is not the server's get 403; JSON bodies must be
    `application/json` (415); a tenant over its quota gets 429 with
    Retry-After; a 5xx carries an error id, never its cause.
security:
  - bearer: []
  - {}
paths:
  /session:
    get:
      summary: How this server authenticates, and as whom this request acts
      operationId: session
      security: [{}]
      responses:
        "200":
          description: the access mode and the tenant
          content:
            application/json:
              schema:
                type: object
                required: [access, authenticated]
                properties:
                  access: {type: string, enum: [open, keys]}
                  authenticated: {type: boolean}
                  tenant: {type: string, nullable: true}
        default: {$ref: "#/components/responses/Problem"}
    post:
      summary: Keep an API key in the dashboard's cookie (HttpOnly, SameSite=Strict)
      operationId: login
      security: [{}]
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              required: [key]
              properties:
                key: {type: string}
      responses:
        "200":
          description: the key is valid; the cookie is set
          content:
            application/json:
              schema:
                type: object
                required: [access]
                properties:
                  access: {type: string}
                  tenant: {type: string}
        "401": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
    delete:
      summary: Forget the dashboard's key
      operationId: logout
      security: [{}]
      responses:
        "204": {description: the cookie is cleared}
        default: {$ref: "#/components/responses/Problem"}
  /:
    get:
      summary: Landing page (OGC)
      operationId: landing
      responses:
        "200":
          description: links to the API's resources
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Landing"}
        default: {$ref: "#/components/responses/Problem"}
  /conformance:
    get:
      summary: Conformance classes (OGC)
      operationId: conformance
      responses:
        "200":
          description: the conformance classes implemented
          content:
            application/json:
              schema:
                type: object
                required: [conformsTo]
                properties:
                  conformsTo: {type: array, items: {type: string}}
        default: {$ref: "#/components/responses/Problem"}
  /openapi.yaml:
    get:
      summary: This document
      operationId: openapi
      responses:
        "200":
          description: the OpenAPI definition
          content:
            application/yaml: {}
        default: {$ref: "#/components/responses/Problem"}
  /healthz:
    get:
      summary: Liveness
      operationId: healthz
      responses:
        "200":
          description: the process is up
          content:
            application/json:
              schema:
                type: object
                required: [status]
                properties:
                  status: {type: string, enum: [ok]}
        default: {$ref: "#/components/responses/Problem"}
  /readyz:
    get:
      summary: Readiness (database reachable, workers alive)
      operationId: readyz
      responses:
        "200":
          description: ready
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Ready"}
        "503":
          description: not ready
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Ready"}
        default: {$ref: "#/components/responses/Problem"}
  /metrics:
    get:
      summary: Prometheus metrics (jobs by status, queue depth, solver seconds)
      operationId: metrics
      responses:
        "200":
          description: metrics in the Prometheus text format
          content:
            text/plain:
              schema: {type: string}
        default: {$ref: "#/components/responses/Problem"}
  /processes:
    get:
      summary: The processes offered (OGC)
      operationId: processes
      responses:
        "200":
          description: the process list
          content:
            application/json:
              schema:
                type: object
                required: [processes, links]
                properties:
                  processes: {type: array, items: {$ref: "#/components/schemas/ProcessSummary"}}
                  links: {type: array, items: {$ref: "#/components/schemas/Link"}}
        default: {$ref: "#/components/responses/Problem"}
  /processes/{processId}:
    get:
      summary: A process's description with its inputs (OGC)
      operationId: process
      parameters:
        - {name: processId, in: path, required: true, schema: {type: string}}
      responses:
        "200":
          description: the process description
          content:
            application/json:
              schema:
                allOf:
                  - {$ref: "#/components/schemas/ProcessSummary"}
                  - type: object
                    required: [inputs, outputs]
                    properties:
                      inputs: {type: object}
                      outputs: {type: object}
        "404": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /processes/{processId}/execution:
    post:
      summary: Execute the process (asynchronous by default)
      description: |
        `Prefer: respond-async` (the default) answers 201 with the job's
        status and its `Location`; `Prefer: respond-sync` waits for the job
        and answers 200 with the result document. `Preference-Applied`
        echoes the preference honoured.
      operationId: execute
      parameters:
        - {name: processId, in: path, required: true, schema: {type: string}}
        - {name: Prefer, in: header, required: false, schema: {type: string, enum: [respond-async, respond-sync]}}
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: "#/components/schemas/Execute"}
      responses:
        "201":
          description: the job was accepted and queued
          headers:
            Location: {schema: {type: string}, description: the job's URL}
          content:
            application/json:
              schema: {$ref: "#/components/schemas/StatusInfo"}
        "200":
          description: with respond-sync, the result document (or the status of a failed job)
          content:
            application/json:
              schema: {type: object}
        "400": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "413": {$ref: "#/components/responses/Problem"}
        "415": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        "503":
          description: the queue is full
          headers:
            Retry-After: {schema: {type: integer}, description: seconds}
          content:
            application/problem+json:
              schema: {$ref: "#/components/schemas/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /jobs:
    get:
      summary: Jobs, newest first (OGC job list)
      operationId: jobs
      parameters:
        - {name: status, in: query, required: false, schema: {type: string}, description: "comma-separated: accepted, running, successful, failed, dismissed"}
        - {name: limit, in: query, required: false, schema: {type: integer, minimum: 1, maximum: 1000, default: 10}}
        - {name: offset, in: query, required: false, schema: {type: integer, minimum: 0, default: 0}}
      responses:
        "200":
          description: a page of jobs, with a `next` link when there are more
          content:
            application/json:
              schema:
                type: object
                required: [jobs, links]
                properties:
                  jobs: {type: array, items: {$ref: "#/components/schemas/StatusInfo"}}
                  links: {type: array, items: {$ref: "#/components/schemas/Link"}}
        "400": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /jobs/{jobId}:
    get:
      summary: A job's status (OGC statusInfo)
      operationId: job
      parameters:
        - {name: jobId, in: path, required: true, schema: {type: string}}
      responses:
        "200":
          description: the job's status
          content:
            application/json:
              schema: {$ref: "#/components/schemas/StatusInfo"}
        "404": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
    delete:
      summary: Dismiss a queued or running job (stopping its solver), or delete a finished one
      operationId: dismiss
      parameters:
        - {name: jobId, in: path, required: true, schema: {type: string}}
      responses:
        "200":
          description: the job's status after the dismissal
          content:
            application/json:
              schema: {$ref: "#/components/schemas/StatusInfo"}
        "404": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /jobs/{jobId}/results:
    get:
      summary: A successful job's result document
      operationId: results
      parameters:
        - {name: jobId, in: path, required: true, schema: {type: string}}
      responses:
        "200":
          description: the result document
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Result"}
        "404":
          description: no such job, or `result-not-ready` while it is queued or running (or ended without a result)
          content:
            application/problem+json:
              schema: {$ref: "#/components/schemas/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /jobs/{jobId}/results.csv:
    get:
      summary: The result as a table, a row per survey segment (or per job) and velocity
      description: >
        Columns segment, start_chainage_m, end_chainage_m, mpd_mm (empty without
        segments), velocity_m_s, patches, failed_patches, mu, mu_std_error,
        mu_ci95_low, mu_ci95_high, mu_patch_std, mu_work, mu_work_ci95_low,
        mu_work_ci95_high, depth_mm, mean_separation_mm, contact_ratio,
        temperature_rise_max_c, persson_mu, target_reached, flagged, flagged_certain.
      operationId: resultsCsv
      parameters:
        - {name: jobId, in: path, required: true, schema: {type: string}}
      responses:
        "200":
          description: the table
          content:
            text/csv:
              schema: {type: string}
        "404": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /jobs/{jobId}/results.geojson:
    get:
      summary: The result over its profile's alignment (RFC 7946), a LineString per segment with its figures
      operationId: resultsGeojson
      parameters:
        - {name: jobId, in: path, required: true, schema: {type: string}}
      responses:
        "200":
          description: a FeatureCollection
          content:
            application/geo+json:
              schema: {type: object}
        "404": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /jobs/{jobId}/patches.csv:
    get:
      summary: Every patch the result counts, a row per (segment, patch, velocity)
      description: >
        Columns segment, patch, velocity_m_s, start_mm, chainage_m, mu, mu_work,
        depth_mm, mean_separation_mm, contact_ratio, temperature_rise_max_c,
        temperature_rise_mean_c, load_work_share, error.
      operationId: patchesCsv
      parameters:
        - {name: jobId, in: path, required: true, schema: {type: string}}
      responses:
        "200":
          description: the patches
          content:
            text/csv:
              schema: {type: string}
        "404": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /profiles:
    get:
      summary: The profiles this tenant may read (its own and the built-ins), newest first
      operationId: profiles
      parameters:
        - {name: limit, in: query, required: false, schema: {type: integer, minimum: 1, maximum: 1000, default: 100}}
        - {name: offset, in: query, required: false, schema: {type: integer, minimum: 0, default: 0}}
      responses:
        "200":
          description: a page of profiles, with a `next` link when there are more
          content:
            application/json:
              schema:
                type: object
                required: [profiles, links]
                properties:
                  profiles: {type: array, items: {$ref: "#/components/schemas/Profile"}}
                  links: {type: array, items: {$ref: "#/components/schemas/Link"}}
        "422": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
    post:
      summary: Upload a texture profile
      description: |
        The body is the file itself (CSV, JSON, the CAPTIF profilometer text or
        ERD), or a `multipart/form-data` form with a file part. The crop is
        stored with the profile and applies to its metrics and to every job on it.
      operationId: uploadProfile
      parameters:
        - {name: name, in: query, required: false, schema: {type: string, minLength: 1, maxLength: 200}, description: "1 to 200 characters, no control characters"}
        - {name: unit, in: query, required: false, schema: {type: string, enum: [m, mm, um, in, ft]}}
        - {name: spacing_mm, in: query, required: false, schema: {type: number}, description: sample spacing of a one-column CSV}
        - {name: format, in: query, required: false, schema: {type: string, enum: [csv, json, captif, erd]}}
        - {name: crop_start_mm, in: query, required: false, schema: {type: number}}
        - {name: crop_end_mm, in: query, required: false, schema: {type: number}}
        - {name: spike_alpha, in: query, required: false, schema: {type: number}, description: MPD spike threshold factor (ISO 3)}
      requestBody:
        required: true
        content:
          text/csv:
            schema: {type: string}
          application/json:
            schema: {type: object}
          text/plain:
            schema: {type: string}
          multipart/form-data:
            schema:
              type: object
              properties:
                file: {type: string, format: binary}
      responses:
        "201":
          description: stored, with its metrics
          headers:
            Location: {schema: {type: string}, description: the profile's URL}
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Profile"}
        "400": {$ref: "#/components/responses/Problem"}
        "413": {$ref: "#/components/responses/Problem"}
        "415": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /profiles/{profileId}:
    get:
      summary: A profile's metadata and metrics
      operationId: profile
      parameters:
        - {name: profileId, in: path, required: true, schema: {type: string}}
      responses:
        "200":
          description: the profile
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Profile"}
        "404": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
    delete:
      summary: Delete a profile (not while a queued or running job uses it)
      operationId: deleteProfile
      parameters:
        - {name: profileId, in: path, required: true, schema: {type: string}}
      responses:
        "204": {description: deleted}
        "404": {$ref: "#/components/responses/Problem"}
        "409": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /profiles/{profileId}/data:
    get:
      summary: The prepared profile (cropped, dropouts filled, detrended) as CSV
      operationId: profileData
      parameters:
        - {name: profileId, in: path, required: true, schema: {type: string}}
      responses:
        "200":
          description: distance_mm,height_mm rows
          content:
            text/csv:
              schema: {type: string}
        "404": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /profiles/{profileId}/alignment:
    put:
      summary: Set a survey line's alignment (chainage to WGS 84 longitude, latitude)
      description: >
        text/csv rows chainage_m,longitude,latitude (a header line allowed),
        chainage increasing, in the frame of the job's start_chainage_m; used by
        GET /jobs/{jobId}/results.geojson.
      operationId: putAlignment
      parameters:
        - {name: profileId, in: path, required: true, schema: {type: string}}
      requestBody:
        required: true
        content:
          text/csv:
            schema: {type: string}
      responses:
        "200":
          description: the alignment's point count and chainage range
          content:
            application/json:
              schema:
                type: object
                properties:
                  profile: {type: string}
                  points: {type: integer}
                  chainage_m: {type: array, items: {type: number}}
        "403": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "415": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
    get:
      summary: A profile's alignment as CSV
      operationId: getAlignment
      parameters:
        - {name: profileId, in: path, required: true, schema: {type: string}}
      responses:
        "200":
          description: chainage_m,longitude,latitude rows
          content:
            text/csv:
              schema: {type: string}
        "404": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
    delete:
      summary: Remove a profile's alignment
      operationId: deleteAlignment
      parameters:
        - {name: profileId, in: path, required: true, schema: {type: string}}
      responses:
        "204": {description: removed}
        "403": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /profiles/{profileId}/psd:
    get:
      summary: The binned one-sided 1D power spectrum and its Hurst fit
      operationId: profilePsd
      parameters:
        - {name: profileId, in: path, required: true, schema: {type: string}}
      responses:
        "200":
          description: the spectrum
          content:
            application/json:
              schema:
                type: object
                required: [q_per_m, c1d_m3, counts]
                properties:
                  q_per_m: {type: array, items: {type: number}}
                  c1d_m3: {type: array, items: {type: number}}
                  counts: {type: array, items: {type: integer}}
                  hurst: {type: number, nullable: true}
                  hurst_fit: {type: object, nullable: true}
        "404": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /materials:
    get:
      summary: The materials this tenant may read, the built-in `tread-default` first
      operationId: materials
      parameters:
        - {name: limit, in: query, required: false, schema: {type: integer, minimum: 1, maximum: 1000, default: 100}}
        - {name: offset, in: query, required: false, schema: {type: integer, minimum: 0, default: 0}}
      responses:
        "200":
          description: a page of materials, with a `next` link when there are more
          content:
            application/json:
              schema:
                type: object
                required: [materials, links]
                properties:
                  materials: {type: array, items: {$ref: "#/components/schemas/Material"}}
                  links: {type: array, items: {$ref: "#/components/schemas/Link"}}
        "422": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
    post:
      summary: Add a material document
      operationId: uploadMaterial
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: "#/components/schemas/MaterialDocument"}
      responses:
        "201":
          description: stored
          headers:
            Location: {schema: {type: string}, description: the material's URL}
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Material"}
        "400": {$ref: "#/components/responses/Problem"}
        "413": {$ref: "#/components/responses/Problem"}
        "415": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /materials/{materialId}:
    get:
      summary: A material
      operationId: material
      parameters:
        - {name: materialId, in: path, required: true, schema: {type: string}}
      responses:
        "200":
          description: the material
          content:
            application/json:
              schema: {$ref: "#/components/schemas/Material"}
        "404": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
  /materials/{materialId}/master-curve:
    get:
      summary: E', E'' and tan delta from 0.01 Hz to 10 GHz at a temperature
      operationId: masterCurve
      parameters:
        - {name: materialId, in: path, required: true, schema: {type: string}}
        - {name: temperature_c, in: query, required: false, schema: {type: number, default: 20}}
      responses:
        "200":
          description: the master curve
          content:
            application/json:
              schema:
                type: object
                required: [material, temperature_c, points]
                properties:
                  material: {type: string}
                  temperature_c: {type: number}
                  points:
                    type: array
                    items:
                      type: object
                      required: [frequency_hz, omega_rad_s, storage_pa, loss_pa, tan_delta]
                      properties:
                        frequency_hz: {type: number}
                        omega_rad_s: {type: number}
                        storage_pa: {type: number}
                        loss_pa: {type: number}
                        tan_delta: {type: number}
        "400": {$ref: "#/components/responses/Problem"}
        "404": {$ref: "#/components/responses/Problem"}
        "422": {$ref: "#/components/responses/Problem"}
        default: {$ref: "#/components/responses/Problem"}
components:
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
      description: an API key from `wetgrip keys create`
  responses:
    Problem:
      description: an RFC 9457 problem
      content:
        application/problem+json:
          schema: {$ref: "#/components/schemas/Problem"}
  schemas:
    Problem:
      type: object
      required: [type, title, status, detail]
      properties:
        type: {type: string}
        title: {type: string}
        status: {type: integer}
        detail: {type: string}
        field: {type: string, description: the offending input, for validation errors}
    Link:
      type: object
      required: [href, rel]
      properties:
        href: {type: string}
        rel: {type: string}
        type: {type: string}
        title: {type: string}
    Landing:
      type: object
      required: [title, links]
      properties:
        title: {type: string}
        description: {type: string}
        links: {type: array, items: {$ref: "#/components/schemas/Link"}}
    Ready:
      type: object
      required: [database_writable, database_same_file, workers_alive, ready]
      properties:
        database_writable: {type: boolean, description: a write to the database succeeded now}
        database_same_file: {type: boolean, description: the database file is still the one this process opened}
        workers_alive: {type: integer}
        ready: {type: boolean}
    ProcessSummary:
      type: object
      required: [id, title, version, jobControlOptions, links]
      properties:
        id: {type: string}
        title: {type: string}
        description: {type: string}
        version: {type: string}
        jobControlOptions: {type: array, items: {type: string}}
        outputTransmission: {type: array, items: {type: string}}
        links: {type: array, items: {$ref: "#/components/schemas/Link"}}
    Execute:
      type: object
      required: [inputs]
      properties:
        inputs: {$ref: "#/components/schemas/ExecuteInputs"}
    # BEGIN ExecuteInputs: generated from wetgrip_core::JobInputs (doc comments, defaults, ranges); UPDATE_OPENAPI=1 cargo test -p wetgrip-service openapi rewrites it
    ExecuteInputs:
      {
        "additionalProperties": false,
        "description": "The job inputs in API units, every one with its MODEL.md default; the\nnames are the `wetgrip simulate` flags with underscores.",
        "properties": {
          "ci_target_rel": {
            "default": null,
            "description": "Precision target on mu: patches are added one at a time until the\n95 % interval's half-width is at most this times |mean mu| (null:\nno target).",
            "format": "double",
            "maximum": 1.0,
            "minimum": 0.0001,
            "nullable": true,
            "type": "number"
          },
          "coupling_length_mm": {
            "default": 0.1,
            "description": "Coupling length l_c, mm.",
            "format": "double",
            "maximum": 100.0,
            "minimum": 0.0,
            "type": "number"
          },
          "elements": {
            "default": 30000,
            "description": "Number of EREs N.",
            "maximum": 10000000,
            "minimum": 1,
            "type": "integer"
          },
          "full_shape": {
            "default": false,
            "description": "Store the deformed shape at full resolution instead of <= 2,000 points.",
            "type": "boolean"
          },
          "inertia": {
            "default": false,
            "description": "Node masses (generalized-alpha); off is the quasi-static limit m = 0.",
            "type": "boolean"
          },
          "loading_time_s": {
            "default": null,
            "description": "Penetration loading time, s (null: contact length / velocity).",
            "format": "double",
            "nullable": true,
            "type": "number"
          },
          "mass_scale": {
            "default": 1.0,
            "description": "Factor on the node mass.",
            "format": "double",
            "type": "number"
          },
          "material": {
            "default": "tread-default",
            "description": "Material id (POST /materials).",
            "type": "string"
          },
          "max_patches": {
            "default": null,
            "description": "Most patches the precision target may use (null: 32, or `patches`\nwhen that is more).",
            "maximum": 1024,
            "minimum": 1,
            "nullable": true,
            "type": "integer"
          },
          "mu_threshold": {
            "default": null,
            "description": "Flag a job or segment whose mean mu is below this (and flag it\ncertain when its interval's upper bound is too); null: no flag.",
            "format": "double",
            "maximum": 10.0,
            "minimum": 0.0,
            "nullable": true,
            "type": "number"
          },
          "patches": {
            "default": null,
            "description": "Patches sampled per job or segment (MODEL.md 7.1; null: 8, lowered\nto the most that do not overlap; 1 is the single patch at the offset).",
            "maximum": 1024,
            "minimum": 1,
            "nullable": true,
            "type": "integer"
          },
          "penetration_steps": {
            "default": 200,
            "description": "Penetration load steps.",
            "maximum": 1000000,
            "minimum": 1,
            "type": "integer"
          },
          "periodic": {
            "default": false,
            "description": "Wrap the profile periodically.",
            "type": "boolean"
          },
          "persson_points_per_decade": {
            "default": 10,
            "description": "Velocities of Persson's dense sweep per decade.",
            "maximum": 100,
            "minimum": 1,
            "type": "integer"
          },
          "persson_q1_max_per_m": {
            "default": 10000000.0,
            "description": "Cap on Persson's upper wavenumber, rad/m.",
            "format": "double",
            "type": "number"
          },
          "pressure_mpa": {
            "default": 0.2,
            "description": "Nominal contact pressure, MPa.",
            "format": "double",
            "maximum": 2.0,
            "minimum": 0.001,
            "type": "number"
          },
          "profile": {
            "description": "Profile id (POST /profiles).",
            "type": "string"
          },
          "profile_offset_mm": {
            "default": 0.0,
            "description": "Contact window offset from the crop start, mm.",
            "format": "double",
            "maximum": 100000000.0,
            "minimum": 0.0,
            "type": "number"
          },
          "rho_inf": {
            "default": 0.8,
            "description": "Generalized-alpha spectral radius.",
            "format": "double",
            "maximum": 1.0,
            "minimum": 0.0,
            "type": "number"
          },
          "rim": {
            "default": "load",
            "description": "Rim control: load or displacement.",
            "oneOf": [
              {
                "description": "Massless rim under the normal load F_N (the paper's, default).",
                "enum": [
                  "load"
                ],
                "type": "string"
              },
              {
                "description": "Rim held at its penetration-end height during friction; mu is then\nreferred to the window's mean normal force.",
                "enum": [
                  "displacement"
                ],
                "type": "string"
              }
            ]
          },
          "road_modulus_gpa": {
            "default": 30.0,
            "description": "Road modulus, GPa.",
            "format": "double",
            "maximum": 1000.0,
            "minimum": 0.001,
            "type": "number"
          },
          "segment_m": {
            "default": null,
            "description": "Survey line segment length, m: a multiple of 0.1 m, at least a\npatch's road (null: the profile is one pavement). Needs\n`profile_offset_mm` 0 and `periodic` off.",
            "format": "double",
            "maximum": 100000.0,
            "minimum": 0.1,
            "nullable": true,
            "type": "number"
          },
          "slide_mm": {
            "default": 10.0,
            "description": "Sliding distance S, mm.",
            "format": "double",
            "maximum": 10000.0,
            "minimum": 0.0001,
            "type": "number"
          },
          "spacing_um": {
            "default": 3.3,
            "description": "ERE spacing, um.",
            "format": "double",
            "maximum": 1000.0,
            "minimum": 0.1,
            "type": "number"
          },
          "start_chainage_m": {
            "default": 0.0,
            "description": "Chainage of the profile's first distance, m (segments report start\nchainage + the crop start in the file's distances + i segment_m).",
            "format": "double",
            "maximum": 10000000.0,
            "minimum": -10000000.0,
            "type": "number"
          },
          "strain": {
            "default": true,
            "description": "Kraus strain softening (when the material has Kraus parameters).",
            "type": "boolean"
          },
          "substeps": {
            "default": 2,
            "description": "Friction steps per ERE spacing.",
            "maximum": 1000,
            "minimum": 1,
            "type": "integer"
          },
          "temperature_c": {
            "default": 20.0,
            "description": "Rubber start temperature, degC (within the material's\n`temperature_range_c`, by default -50 to 300).",
            "format": "double",
            "type": "number"
          },
          "thermal": {
            "default": true,
            "description": "Per-ERE temperature (flash layer).",
            "type": "boolean"
          },
          "thermal_layer_mm": {
            "default": null,
            "description": "Flash layer thickness, mm (null: the thermal diffusion length).",
            "format": "double",
            "nullable": true,
            "type": "number"
          },
          "tread_height_mm": {
            "default": 10.0,
            "description": "Tread height L0, mm.",
            "format": "double",
            "maximum": 100.0,
            "minimum": 0.01,
            "type": "number"
          },
          "velocities_m_s": {
            "default": [
              0.1,
              1.0,
              3.0,
              10.0,
              30.0
            ],
            "description": "Sliding velocities, m/s.",
            "items": {
              "format": "double",
              "type": "number"
            },
            "maxItems": 100,
            "minItems": 1,
            "type": "array"
          },
          "windows": {
            "default": 24,
            "description": "Report windows.",
            "minimum": 1,
            "type": "integer"
          }
        },
        "required": [
          "profile"
        ],
        "type": "object"
      }
    # END ExecuteInputs
    StatusInfo:
      type: object
      required: [jobID, processID, type, status, links]
      properties:
        jobID: {type: string}
        processID: {type: string}
        type: {type: string, enum: [process]}
        status: {type: string, enum: [accepted, running, successful, failed, dismissed]}
        message: {type: string, nullable: true}
        progress: {type: integer, minimum: 0, maximum: 100}
        created: {type: string}
        started: {type: string, nullable: true}
        finished: {type: string, nullable: true}
        updated: {type: string}
        attempts: {type: integer}
        links: {type: array, items: {$ref: "#/components/schemas/Link"}}
    Result:
      type: object
      required: [results, persson, warnings, settings, provenance]
      properties:
        results:
          type: array
          items:
            type: object
            required: [velocity_m_s, penetration, friction, persson_mu]
            properties:
              velocity_m_s: {type: number}
              penetration: {type: object}
              friction: {type: object}
              persson_mu: {type: number}
              persson_contact_ratio: {type: number}
        persson: {type: object}
        warnings: {type: array, items: {type: string}}
        settings: {type: object}
        provenance: {type: object}
    Profile:
      type: object
      required: [id, name, format, sha256, metrics, created, links]
      properties:
        id: {type: string}
        name: {type: string}
        format: {type: string}
        unit: {type: string, nullable: true}
        spacing_mm: {type: number, nullable: true}
        crop_start_mm: {type: number, nullable: true}
        crop_end_mm: {type: number, nullable: true}
        sha256: {type: string}
        metrics:
          type: object
          description: mpd_mm, etd_mm, rms_mm, hurst, valid, segments and more
        created: {type: string}
        links: {type: array, items: {$ref: "#/components/schemas/Link"}}
    MaterialDocument:
      type: object
      required: [name, prony, wlf, poisson_ratio, density_kg_m3, specific_heat_j_kg_k, conductivity_w_m_k]
      properties:
        name: {type: string, minLength: 1, maxLength: 200}
        description: {type: string, maxLength: 10000}
        prony:
          type: object
          required: [e0_pa, terms]
          properties:
            e0_pa: {type: number}
            terms:
              type: array
              items:
                type: object
                required: [e_pa, tau_s]
                properties:
                  e_pa: {type: number}
                  tau_s: {type: number}
        wlf:
          type: object
          required: [c1, c2_k, t_ref_c]
          properties:
            c1: {type: number}
            c2_k: {type: number}
            t_ref_c: {type: number}
        kraus:
          type: object
          required: [eps_c, m, storage_ratio, loss_peak_ratio]
          properties:
            eps_c: {type: number}
            m: {type: number}
            storage_ratio: {type: number}
            loss_peak_ratio: {type: number}
        poisson_ratio: {type: number}
        density_kg_m3: {type: number}
        specific_heat_j_kg_k: {type: number}
        conductivity_w_m_k: {type: number}
        temperature_range_c:
          type: array
          items: {type: number}
          minItems: 2
          maxItems: 2
          description: "[min, max] degC the compound's data hold for (default [-50, 300]); start and flash temperatures must stay inside"
    Material:
      type: object
      required: [id, name, document, sha256, builtin, created, links]
      properties:
        id: {type: string}
        name: {type: string}
        document: {$ref: "#/components/schemas/MaterialDocument"}
        sha256: {type: string}
        builtin: {type: boolean}
        created: {type: string}
        links: {type: array, items: {$ref: "#/components/schemas/Link"}}
