using System;
using System.Collections.Generic;
using System.IO;
using System.Runtime.CompilerServices;
using Bcssn.Sim.Protocol;

namespace Bcssn.Sim.Tests
{
    /// <summary>
    /// The committed golden vectors (unity_protocol/golden/*.bin) and the same messages built in C#, value for
    /// value as unity_protocol/golden.py builds them. The directory is BCSSN_GOLDEN_DIR, or found next to this
    /// source file (Tests/ -> unity/ -> unity_protocol/golden), which also holds when Unity references the
    /// package from a checkout of the repository ("file:" dependency).
    /// </summary>
    public static class GoldenVectors
    {
        /// <summary>Every golden vector name, i.e. golden/{name}.bin.</summary>
        public static readonly string[] Names =
        {
            "hello", "server_info", "observation", "observation_raster", "observation_camera", "map", "action", "episode_end", "error",
        };

        /// <summary>The bytes of golden/{name}.bin.</summary>
        public static byte[] Bytes(string name)
        {
            string path = Path.Combine(Directory(), name + ".bin");
            if (!File.Exists(path))
                throw new FileNotFoundException("golden vector missing; set BCSSN_GOLDEN_DIR to unity_protocol/golden", path);
            return File.ReadAllBytes(path);
        }

        /// <summary>The golden directory.</summary>
        public static string Directory([CallerFilePath] string thisFile = "")
        {
            string fromEnvironment = System.Environment.GetEnvironmentVariable("BCSSN_GOLDEN_DIR");
            if (!string.IsNullOrEmpty(fromEnvironment)) return fromEnvironment;
            return Path.GetFullPath(Path.Combine(Path.GetDirectoryName(thisFile), "..", "..", "golden"));
        }

        /// <summary>The golden vectors are a 1.0.0 sender's bytes: every later 1.x reads them unchanged.</summary>
        public const string Version = "1.0.0";

        /// <summary>The message golden/{name}.bin holds, built in C#.</summary>
        public static Message Build(string name)
        {
            Message message = BuildCurrent(name);
            message.ProtocolVersion = Version;
            return message;
        }

        private static Message BuildCurrent(string name)
        {
            switch (name)
            {
                case "hello": return new WorldHello { WorldId = "unity-1", WorldName = "golden", Mode = SteppingMode.Lockstep };
                case "server_info":
                    return new ServerInfo
                    {
                        ServerId = "srv", Planner = "expert", Capabilities = new List<string> { "lockstep", "streaming" },
                        MaxMessageBytes = 8388608, Worlds = 2,
                    };
                case "observation": return Observation();
                case "observation_raster": return ObservationWithRaster();
                case "observation_camera": return ObservationWithCamera();
                case "map": return Map();
                case "action":
                    return new ActionMessage
                    {
                        WorldId = "unity-1", EpisodeId = 3, Step = 42, TrajectoryEgo = Waypoints(0.75), TrajectoryWorld = Waypoints(1.5),
                        Controls = new Controls { DriveForceN = 1200.5, BrakeForceN = 0.0, SteeringRad = -0.03125 }, PlannerLatencyMs = 3.5,
                    };
                case "episode_end":
                    return new EpisodeEnd
                    {
                        WorldId = "unity-1", EpisodeId = 3, Scenario = "cut_in", Seed = 11, Steps = 300, Miles = 0.25,
                        Collisions = new Dictionary<CollisionType, long> { { CollisionType.Front, 1 } },
                    };
                case "error":
                    return new ErrorMessage { WorldId = "unity-1", Code = ErrorCode.NonFinite, Text = "ego.x_m is NaN", Field = "ego.x_m", Step = 42 };
                default: throw new ArgumentException("no golden message " + name, nameof(name));
            }
        }

        private static Observation Observation()
        {
            return new Observation
            {
                WorldId = "unity-1", EpisodeId = 3, Step = 42, SimTimeS = 4.25,
                Ego = new EgoState { XM = 10.5, YM = -2.25, YawRad = 0.5, VxMps = 7.5, VyMps = 0.125, YawRateRadps = 0.0625 },
                Agents = new List<AgentBox>
                {
                    new AgentBox { TrackId = 7, XM = 30.0, YM = 3.5, YawRad = -0.25, LengthM = 4.5, WidthM = 2.0, VxMps = 6.0, Label = AgentLabel.Truck },
                    new AgentBox { TrackId = 9, XM = 12.0, YM = 8.0, YawRad = 1.5, LengthM = 0.75, WidthM = 0.75, Label = AgentLabel.Pedestrian },
                },
                Collisions = new List<CollisionEvent> { new CollisionEvent { TrackId = 7, Type = CollisionType.Side, SimTimeS = 4.25 } },
            };
        }

        private static Observation ObservationWithRaster()
        {
            var values = new float[224 * 224 * 5];
            for (int i = 0; i < values.Length; i++) values[i] = (i % 4) / 4.0f;
            return new Observation
            {
                WorldId = "unity-1", EpisodeId = 3, Step = 43, SimTimeS = 4.375,
                Raster = new Float32Array(new[] { 224, 224, 5 }, values),
            };
        }

        private static Observation ObservationWithCamera()
        {
            var pixels = new byte[4 * 6 * 3];
            for (int i = 0; i < pixels.Length; i++) pixels[i] = (byte)i;
            return new Observation
            {
                WorldId = "unity-1",
                Camera = new CameraFrame
                {
                    Intrinsics = new CameraIntrinsics { FxPx = 800.0, FyPx = 800.0, CxPx = 320.0, CyPx = 240.0, WidthPx = 640, HeightPx = 480 },
                    Pose = new CameraPose
                    {
                        Rotation = new[] { new Point3(0.0, 0.0, 1.0), new Point3(-1.0, 0.0, 0.0), new Point3(0.0, -1.0, 0.0) },
                        TranslationM = new Point3(1.5, 0.0, 1.25),
                    },
                    Image = new UInt8Array(new[] { 4, 6, 3 }, pixels),
                    Detections = new List<PixelDetection> { new PixelDetection { UPx = 330.5, VPx = 260.25, TrackId = 4 } },
                },
            };
        }

        private static MapMessage Map()
        {
            return new MapMessage
            {
                WorldId = "unity-1", EpisodeId = 3, Route = new List<string> { "a" },
                Lanes = new List<Lane>
                {
                    new Lane
                    {
                        LaneId = "a",
                        Centerline = new List<Point2> { new Point2(0.0, 0.0), new Point2(50.0, 0.0) },
                        LeftBoundary = new List<Point2> { new Point2(0.0, 1.75), new Point2(50.0, 1.75) },
                        RightBoundary = new List<Point2> { new Point2(0.0, -1.75), new Point2(50.0, -1.75) },
                        Successors = new List<string> { "b" },
                    },
                },
                Crosswalks = new List<List<Point2>>
                {
                    new List<Point2> { new Point2(20.0, -2.0), new Point2(22.0, -2.0), new Point2(22.0, 2.0), new Point2(20.0, 2.0) },
                },
            };
        }

        private static List<Waypoint> Waypoints(double scale)
        {
            var points = new List<Waypoint>();
            for (int i = 0; i < 12; i++) points.Add(new Waypoint { XM = scale * (i + 1), YM = 0.25 * i, YawRad = 0.0625 * i });
            return points;
        }
    }
}
