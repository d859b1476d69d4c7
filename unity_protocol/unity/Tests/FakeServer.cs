using System.Collections.Generic;
using Bcssn.Sim.Protocol;

namespace Bcssn.Sim.Tests
{
    /// <summary>
    /// The server's side of the protocol on an <see cref="InMemoryTransport"/>, just enough to drive a session:
    /// handshake (version check), map and episode acknowledgements, lockstep steps, streaming actions, restarts.
    /// </summary>
    public sealed class FakeServer
    {
        private readonly InMemoryTransport transport;
        private readonly string worldId;
        private readonly HashSet<string> knownWorlds = new HashSet<string>();

        /// <summary>Serves <paramref name="worldId"/> on <paramref name="transport"/> (call <see cref="Start"/>).</summary>
        public FakeServer(InMemoryTransport transport, string worldId)
        {
            this.transport = transport;
            this.worldId = worldId;
            ProtocolVersion = WireVersion.Current;
        }

        /// <summary>The version the server announces.</summary>
        public string ProtocolVersion { get; set; }

        /// <summary>When true, step queries get no reply (a stalled planner).</summary>
        public bool Stalled { get; set; }

        /// <summary>When true, maps are refused as invalid.</summary>
        public bool RefuseMaps { get; set; }

        /// <summary>Maps received.</summary>
        public int MapsReceived { get; private set; }

        /// <summary>Observations received (lockstep and streaming).</summary>
        public int ObservationsReceived { get; private set; }

        /// <summary>Declares the queryables.</summary>
        public void Start()
        {
            transport.Queryables[Keys.Hello(worldId)] = OnHello;
            transport.Queryables[Keys.Map(worldId)] = OnMap;
            transport.Queryables[Keys.Step(worldId)] = OnStep;
            transport.Queryables[Keys.Episode(worldId)] = payload => Codec.Encode(Info());
            transport.PutHandlers[Keys.Observation(worldId)] = OnStreamedObservation;
        }

        /// <summary>Goes away (no queryables: queries get no reply).</summary>
        public void Stop()
        {
            transport.Queryables.Clear();
            transport.PutHandlers.Clear();
        }

        /// <summary>Stops and starts again, forgetting every world (as a restarted process does).</summary>
        public void Restart()
        {
            Stop();
            knownWorlds.Clear();
            Start();
        }

        /// <summary>Puts an ErrorMessage on the world's error key.</summary>
        public void PublishError(ErrorCode code, string text)
        {
            transport.Publish(Keys.Error(worldId), Codec.Encode(new ErrorMessage { WorldId = worldId, Code = code, Text = text }));
        }

        private byte[] OnHello(byte[] payload)
        {
            WorldHello hello;
            try { hello = Codec.Decode<WorldHello>(payload); }
            catch (ProtocolException refused) { return Refusal(refused.Code, refused.Detail, null); }
            knownWorlds.Add(hello.WorldId);
            return Codec.Encode(Info());
        }

        private byte[] OnMap(byte[] payload)
        {
            if (!knownWorlds.Contains(worldId)) return Refusal(ErrorCode.UnknownWorld, "map before hello", null);
            Codec.Decode<MapMessage>(payload);
            if (RefuseMaps) return Refusal(ErrorCode.Invalid, "at least 2 points", null);
            MapsReceived++;
            return Codec.Encode(Info());
        }

        private byte[] OnStep(byte[] payload)
        {
            if (Stalled) return null;
            if (!knownWorlds.Contains(worldId)) return Refusal(ErrorCode.UnknownWorld, "observation before hello", null);
            Observation observation = Codec.Decode<Observation>(payload);
            ObservationsReceived++;
            if (observation.Ego.VxMps < 0) return Refusal(ErrorCode.Invalid, "reversing is not planned", observation.Step);
            return Codec.Encode(Plan(observation));
        }

        private void OnStreamedObservation(byte[] payload)
        {
            Observation observation = Codec.Decode<Observation>(payload);
            ObservationsReceived++;
            if (!Stalled) transport.Publish(Keys.Action(worldId), Codec.Encode(Plan(observation)));
        }

        private ActionMessage Plan(Observation observation)
        {
            var ego = new List<Waypoint>();
            var world = new List<Waypoint>();
            for (int i = 1; i <= ActionMessage.TrajectorySteps; i++)
            {
                ego.Add(new Waypoint { XM = i, YM = 0, YawRad = 0 });
                world.Add(new Waypoint { XM = observation.Ego.XM + i, YM = observation.Ego.YM, YawRad = 0 });
            }
            return new ActionMessage
            {
                ProtocolVersion = ProtocolVersion, WorldId = worldId, EpisodeId = observation.EpisodeId, Step = observation.Step,
                TrajectoryEgo = ego, TrajectoryWorld = world, Controls = new Controls { DriveForceN = 500.0, BrakeForceN = 0.0, SteeringRad = 0.01 },
                PlannerLatencyMs = 1.0,
            };
        }

        private ServerInfo Info()
        {
            return new ServerInfo
            {
                ProtocolVersion = ProtocolVersion, ServerId = "fake", Planner = "straight", MaxMessageBytes = 8388608,
                Capabilities = new List<string> { "lockstep", "streaming" }, Worlds = knownWorlds.Count,
            };
        }

        private byte[] Refusal(ErrorCode code, string text, long? step)
        {
            return Codec.Encode(new ErrorMessage { ProtocolVersion = ProtocolVersion, WorldId = worldId, Code = code, Text = text, Step = step });
        }
    }
}
