using System.Collections.Generic;
using Bcssn.Sim.Frames;
using Bcssn.Sim.Geometry;
using Bcssn.Sim.Protocol;

namespace Bcssn.Sim.ReferenceClient
{
    /// <summary>
    /// The reference Unity scene (bridge/unity_client.py ReferenceScene is its Python twin: keep the two in step).
    /// Unity frame: one straight lane along +Z centred on x = 0; the ego at the origin (its box centre 0.5 m up)
    /// driving +Z at 10 m/s; one lead car in the lane ahead at constant speed. The seed sets the lead car's gap
    /// (30 to 50 m) and speed (6 to 9 m/s).
    /// </summary>
    public sealed class ReferenceScene
    {
        /// <summary>The lead car's track id.</summary>
        public const long LeadTrackId = 1;
        private const double LaneWidthM = 3.5;

        /// <summary>The scene of <paramref name="seed"/>.</summary>
        public ReferenceScene(long seed)
        {
            Seed = seed;
            LeadGapM = 30.0 + 5.0 * (seed % 5);
            LeadSpeedMps = 6.0 + seed % 4;
        }

        /// <summary>The seed the scene was made from.</summary>
        public long Seed { get; private set; }

        /// <summary>The lead car's start, m ahead of the ego's centre (Unity +Z).</summary>
        public double LeadGapM { get; private set; }

        /// <summary>The lead car's speed along +Z, m/s.</summary>
        public double LeadSpeedMps { get; private set; }

        /// <summary>The ego at the episode's start.</summary>
        public UnityBody StartEgo()
        {
            return new UnityBody { Position = new Vec3(0.0, 0.5, 0.0), Rotation = new Quat(0, 0, 0, 1), Velocity = new Vec3(0.0, 0.0, 10.0) };
        }

        /// <summary>The road users at observation <paramref name="step"/> (time step x dt).</summary>
        public List<KeyValuePair<long, UnityBody>> AgentsAt(long step, double dtS)
        {
            var lead = new UnityBody
            {
                Position = new Vec3(0.0, 0.5, LeadGapM + LeadSpeedMps * (step * dtS)),
                Rotation = new Quat(0, 0, 0, 1),
                Velocity = new Vec3(0.0, 0.0, LeadSpeedMps),
            };
            return new List<KeyValuePair<long, UnityBody>> { new KeyValuePair<long, UnityBody>(LeadTrackId, lead) };
        }

        /// <summary>The lane map (planner frame), as BcssnLaneMap would send it.</summary>
        public MapMessage Map(string worldId, long episodeId)
        {
            List<Point2> centerline = UnityScene.Polyline(new[] { new Vec3(0.0, 0.0, -50.0), new Vec3(0.0, 0.0, 800.0) });
            List<Point2> left, right;
            LaneGeometry.Boundaries(centerline, LaneWidthM, out left, out right);
            return new MapMessage
            {
                WorldId = worldId, EpisodeId = episodeId, Route = new List<string> { "main" },
                Lanes = new List<Lane> { new Lane { LaneId = "main", Centerline = centerline, LeftBoundary = left, RightBoundary = right } },
            };
        }
    }
}
