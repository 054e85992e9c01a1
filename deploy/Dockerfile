# One slim image for every Skytether service and for the routers of a mesh; the command picks:
#   docker run skytether serve planner --connect tcp/router:7447 --config /etc/skytether/planner.json5
#   docker run skytether router --listen tcp/0.0.0.0:7447 --config /etc/zenoh/router.json5
# No credentials are baked in: the Zenoh configs (users and passwords) are mounted at run time,
# as compose secrets (compose.yaml) or Kubernetes Secrets (k8s/).
FROM python:3.11-slim AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY schemas ./schemas
COPY planners ./planners
COPY simulator ./simulator
COPY services ./services
RUN pip install --no-cache-dir --prefix=/install .

FROM python:3.11-slim
RUN useradd --create-home --uid 10001 skytether
COPY --from=build /install /usr/local
USER skytether
WORKDIR /home/skytether
ENV PYTHONUNBUFFERED=1
ENTRYPOINT ["skytether"]
CMD ["--help"]
